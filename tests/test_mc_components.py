"""Unit tests of the building blocks of the Monte Carlo algorithms.

- `sb3_mc.common.returns`: discounted returns of padded (time, episode) batches and first-visit masks.
- `sb3_mc.common.averaging`: sample averages, time-weighted averages, constant step sizes.
- `sb3_mc.common.episode_log`: the ring of running episodes and the batches of finished ones.
- `sb3_mc.common.tabular_spaces`: state indexing of Discrete / MultiDiscrete / Tuple observations.

Every expected value here is worked out by hand (or by a plain Python loop) in the test itself.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from gymnasium import spaces

from sb3_mc.common.averaging import RecencyClock, accumulate
from sb3_mc.common.episode_log import EpisodeBatch, EpisodeLog
from sb3_mc.common.returns import discounted_returns, first_visit_mask
from sb3_mc.common.tabular_spaces import StateIndexer, check_tabular_spaces


def reference_returns(rewards: np.ndarray, gamma: float) -> np.ndarray:
    """G_t = r_t + gamma G_{t+1}, column by column, in a plain Python loop."""
    out = np.zeros(rewards.shape, dtype=np.float64)
    for k in range(rewards.shape[1]):
        g = 0.0
        for t in range(rewards.shape[0] - 1, -1, -1):
            g = float(rewards[t, k]) + gamma * g
            out[t, k] = g
    return out


# --------------------------------------------------------------------------------------- returns
class TestDiscountedReturns:
    def test_hand_computed_gamma_half(self):
        # One episode of rewards 1, 2, 4: G2 = 4, G1 = 2 + 0.5 * 4 = 4, G0 = 1 + 0.5 * 4 = 3.
        rewards = np.array([[1.0], [2.0], [4.0]])
        np.testing.assert_array_equal(discounted_returns(rewards, 0.5), [[3.0], [4.0], [4.0]])

    def test_gamma_one_is_reverse_cumsum(self):
        rewards = np.array([[1.0, -1.0], [2.0, 0.5], [3.0, 0.0]])  # column 2 padded with a zero
        np.testing.assert_array_equal(discounted_returns(rewards, 1.0), [[6.0, -0.5], [5.0, 0.5], [3.0, 0.0]])

    def test_columns_are_independent_and_padding_adds_nothing(self):
        rewards = np.array([[1.0, 10.0], [1.0, 0.0], [1.0, 0.0]])  # episode 2 has length 1
        returns = discounted_returns(rewards, 0.9)
        np.testing.assert_allclose(returns[:, 0], [1 + 0.9 + 0.81, 1 + 0.9, 1.0])
        np.testing.assert_allclose(returns[:, 1], [10.0, 0.0, 0.0])

    def test_empty_batch(self):
        returns = discounted_returns(np.zeros((0, 3)), 0.9)
        assert returns.shape == (0, 3)
        assert returns.dtype == np.float64

    @pytest.mark.parametrize("gamma", [0.999, 0.9, 0.5, 0.01])
    def test_matches_loop_on_random_batch(self, gamma):
        rng = np.random.default_rng(0)
        rewards = rng.normal(size=(50, 7))
        np.testing.assert_allclose(discounted_returns(rewards, gamma), reference_returns(rewards, gamma), rtol=1e-10)

    @pytest.mark.parametrize("gamma", [0.5, 0.9])
    def test_long_episodes_do_not_underflow(self, gamma):
        # gamma**n_rows underflows far below 1e-150 here, so the blocked computation is used.
        rng = np.random.default_rng(1)
        rewards = rng.uniform(-1, 1, size=(4000, 3))
        assert gamma ** rewards.shape[0] < 1e-150
        returns = discounted_returns(rewards, gamma)
        assert np.all(np.isfinite(returns))
        np.testing.assert_allclose(returns, reference_returns(rewards, gamma), rtol=1e-9, atol=1e-12)


class TestFirstVisitMask:
    def test_hand_example(self):
        # Column 0 visits keys 3, 5, 3, 7; column 1 visits 5, 5 and is padded (invalid) afterwards.
        keys = np.array([[3, 5], [5, 5], [3, 0], [7, 0]])
        valid = np.array([[True, True], [True, True], [True, False], [True, False]])
        expected = np.array([[True, True], [True, False], [False, False], [True, False]])
        np.testing.assert_array_equal(first_visit_mask(keys, valid), expected)

    def test_same_key_in_different_episodes_counts_separately(self):
        keys = np.array([[4, 4, 4]])
        valid = np.ones((1, 3), dtype=bool)
        np.testing.assert_array_equal(first_visit_mask(keys, valid), [[True, True, True]])

    def test_invalid_entries_never_selected(self):
        keys = np.array([[1, 2], [1, 2]])
        valid = np.array([[False, True], [True, False]])
        # Column 0: the first *valid* occurrence of key 1 is at t = 1.
        np.testing.assert_array_equal(first_visit_mask(keys, valid), [[False, True], [True, False]])

    def test_matches_loop_on_random_batch(self):
        rng = np.random.default_rng(2)
        keys = rng.integers(0, 6, size=(40, 9))
        lengths = rng.integers(0, 41, size=9)
        valid = np.arange(40)[:, None] < lengths[None, :]
        expected = np.zeros_like(valid)
        for k in range(9):
            seen = set()
            for t in range(lengths[k]):
                if keys[t, k] not in seen:
                    seen.add(keys[t, k])
                    expected[t, k] = True
        np.testing.assert_array_equal(first_visit_mask(keys, valid), expected)


# ------------------------------------------------------------------------------------- averaging
def feed_one_by_one(returns, alpha=None, weights_by_time=None, key=0, size=3):
    """Feed one return per batch; the t-th batch weighs weights_by_time[t] (1 throughout by default)."""
    table = np.zeros(size)
    weights = np.zeros(size)
    counts = np.zeros(size, dtype=np.int64)
    for t, g in enumerate(returns):
        w = 1.0 if weights_by_time is None else weights_by_time[t]
        accumulate(table, weights, counts, np.array([key]), np.array([float(g)]), alpha, w)
    return table, counts


class TestAveraging:
    def test_plain_sample_average(self):
        table, counts = feed_one_by_one([1.0, 2.0, 3.0, 6.0])
        assert table[0] == pytest.approx(3.0, abs=1e-12)
        assert counts.tolist() == [4, 0, 0]
        assert table[1] == 0.0 and table[2] == 0.0

    def test_time_weights_squared(self):
        # recency 2 at episodes 1, 2, 3, 4: weights 1, 4, 9, 16 -> (1 + 8 + 27 + 96) / 30.
        clock = RecencyClock(2)
        weights = [clock.weight(t, []) for t in (1, 2, 3, 4)]
        assert weights == [1.0, 4.0, 9.0, 16.0]
        table, _ = feed_one_by_one([1.0, 2.0, 3.0, 6.0], weights_by_time=weights)
        assert table[0] == pytest.approx(132 / 30, abs=1e-12)

    def test_weighted_batches_equal_numpy_average(self):
        rng = np.random.default_rng(3)
        returns = rng.normal(size=30)
        w = rng.uniform(0.1, 5.0, size=30)
        table, _ = feed_one_by_one(returns, weights_by_time=w)
        assert table[0] == pytest.approx(np.average(returns, weights=w), rel=1e-10)

    def test_stale_returns_fade_by_time_not_by_count(self):
        # 100 old returns of -10 at t = 1, then one new return of 1 at t = 100 with recency 1: the old ones
        # weigh 100 in total, the new one 100, so the mean is halfway, not 1/101 of the way.
        table = np.zeros(1)
        weights = np.zeros(1)
        counts = np.zeros(1, dtype=np.int64)
        accumulate(table, weights, counts, np.zeros(100, dtype=np.int64), np.full(100, -10.0), None, 1.0)
        accumulate(table, weights, counts, np.array([0]), np.array([1.0]), None, 100.0)
        assert table[0] == pytest.approx(-4.5)
        assert counts[0] == 101

    def test_clock_rescales_without_changing_the_averages(self):
        clock = RecencyClock(3)
        table, weights, counts = np.zeros(2), np.zeros(2), np.zeros(2, dtype=np.int64)
        reference = []
        for t, g in ((10, 1.0), (10**40, 2.0), (10**60, 5.0)):
            w = clock.weight(t, [weights])
            accumulate(table, weights, counts, np.array([0]), np.array([g]), None, w)
            reference.append((float(t) ** 3, g))
        assert clock.t_ref > 1.0 and np.isfinite(weights).all() and weights.max() < 1e300
        ws = np.array([w for w, _ in reference])
        gs = np.array([g for _, g in reference])
        assert table[0] == pytest.approx(float((ws * gs).sum() / ws.sum()), rel=1e-9)

    def test_recency_zero_is_always_weight_one(self):
        clock = RecencyClock(0)
        assert {clock.weight(t, []) for t in (0, 1, 10**9)} == {1.0}
        assert {RecencyClock(0, horizon=10.0).weight(t, []) for t in (0, 1, 10**9)} == {1.0}

    def test_the_clock_levels_off_at_its_horizon(self):
        # tau = t / (1 + t / H): about t well before H, H / 2 at t = H, H in the limit; no horizon: tau = t.
        clock = RecencyClock(2, horizon=1000.0)
        assert clock.time(10) == pytest.approx(10 / 1.01) and clock.time(1000) == pytest.approx(500.0)
        assert clock.time(10**12) == pytest.approx(1000.0, rel=1e-6)
        assert clock.weight(1000, []) == pytest.approx(500.0**2)
        assert RecencyClock(2).time(10**12) == 1e12 and RecencyClock(2).weight(10, []) == 100.0
        clock.configure(1, None)  # set anew (as a clock saved by an older version, without a horizon, is)
        assert clock.weight(10, []) == 10.0

    def test_constant_alpha(self):
        # Q = 0 + 0.5 (4 - 0) = 2, then 2 + 0.5 (8 - 2) = 5.
        table, counts = feed_one_by_one([4.0, 8.0], alpha=0.5)
        assert table[0] == pytest.approx(5.0)
        assert counts[0] == 2

    def test_constant_alpha_batch_of_m_returns(self):
        # m returns of one key in one batch: the old value keeps (1 - alpha)**m, the batch mean gets the rest.
        table = np.array([1.0, 0.0])
        counts = np.array([5, 0])
        accumulate(table, np.zeros(2), counts, np.array([0, 0, 0]), np.array([2.0, 4.0, 6.0]), 0.5)
        assert table[0] == pytest.approx(0.125 * 1.0 + 0.875 * 4.0)
        assert counts.tolist() == [8, 0]

    def test_alpha_one_keeps_only_the_latest(self):
        table, _ = feed_one_by_one([4.0, -3.0, 7.0], alpha=1.0)
        assert table[0] == pytest.approx(7.0)

    def test_plain_average_batch_equals_one_by_one(self):
        rng = np.random.default_rng(4)
        keys = rng.integers(0, 5, size=200)
        returns = rng.normal(size=200)
        batch_table, batch_counts = np.zeros(5), np.zeros(5, dtype=np.int64)
        accumulate(batch_table, np.zeros(5), batch_counts, keys, returns, None)
        for k in range(5):
            assert batch_table[k] == pytest.approx(returns[keys == k].mean(), rel=1e-10)
            assert batch_counts[k] == np.count_nonzero(keys == k)

    def test_returns_touched_keys_and_ignores_empty(self):
        table, weights, counts = np.zeros(6), np.zeros(6), np.zeros(6, dtype=np.int64)
        touched = accumulate(table, weights, counts, np.array([4, 1, 4]), np.array([1.0, 2.0, 3.0]), None)
        assert sorted(touched.tolist()) == [1, 4]
        before = table.copy()
        touched = accumulate(table, weights, counts, np.array([], dtype=np.int64), np.array([]), None)
        assert touched.size == 0
        np.testing.assert_array_equal(table, before)

    def test_large_table_path_matches_small(self):
        # Tables above 65,536 entries use np.unique instead of a dense bincount.
        rng = np.random.default_rng(5)
        keys_small = rng.integers(0, 100, size=500)
        returns = rng.normal(size=500)
        small, small_n = np.zeros(100), np.zeros(100, dtype=np.int64)
        accumulate(small, np.zeros(100), small_n, keys_small, returns, None, 2.0)
        big, big_n = np.zeros(70_000), np.zeros(70_000, dtype=np.int64)
        offset = 69_000
        touched = accumulate(big, np.zeros(70_000), big_n, keys_small + offset, returns, None, 2.0)
        np.testing.assert_allclose(big[offset : offset + 100], small, rtol=1e-12)
        np.testing.assert_array_equal(big_n[offset : offset + 100], small_n)
        assert big[:offset].sum() == 0.0
        assert set(touched.tolist()) == set((np.unique(keys_small) + offset).tolist())


# ----------------------------------------------------------------------------------- episode log
class TestEpisodeLog:
    def test_pop_pending_pads_and_orders(self):
        log = EpisodeLog(n_envs=2, capacity=8)
        log.append(np.array([0, 10]), np.array([1, 2]), np.array([0.5, -1.0]))
        log.append(np.array([1, 11]), np.array([0, 3]), np.array([1.5, -2.0]))
        log.end(np.array([0]), np.array([False]))  # env 0: 2 steps
        log.append(np.array([5, 12]), np.array([2, 1]), np.array([9.0, -3.0]))
        log.end(np.array([1]), np.array([True]))  # env 1: 3 steps, truncated
        assert log.n_pending == 2
        assert log.lengths().tolist() == [1, 0]
        batch, truncated = log.pop_pending()
        assert isinstance(batch, EpisodeBatch)
        assert log.n_pending == 0
        assert batch.envs.tolist() == [0, 1]
        assert batch.lengths.tolist() == [2, 3]
        assert truncated.tolist() == [False, True]
        np.testing.assert_array_equal(batch.valid, [[True, True], [True, True], [False, True]])
        np.testing.assert_array_equal(batch.states[:2, 0], [0, 1])
        np.testing.assert_array_equal(batch.states[:, 1], [10, 11, 12])
        np.testing.assert_array_equal(batch.actions[:, 1], [2, 3, 1])
        np.testing.assert_array_equal(batch.rewards, [[0.5, -1.0], [1.5, -2.0], [0.0, -3.0]])
        assert batch.rewards.dtype == np.float64

    def test_running_episode_is_not_popped(self):
        log = EpisodeLog(n_envs=2, capacity=8)
        for t in range(3):
            log.append(np.array([t, 100 + t]), np.zeros(2, dtype=int), np.ones(2))
        log.end(np.array([1]), np.array([False]))
        batch, _ = log.pop_pending()
        assert batch.envs.tolist() == [1]
        assert log.lengths().tolist() == [3, 0]
        assert log.longest() == 3

    def test_grows_for_long_episodes(self):
        log = EpisodeLog(n_envs=1, capacity=4)
        for t in range(37):
            log.append(np.array([t]), np.array([t % 4]), np.array([float(t)]))
        assert log.capacity >= 37
        log.end(np.array([0]), np.array([False]))
        batch, _ = log.pop_pending()
        np.testing.assert_array_equal(batch.states[:, 0], np.arange(37))
        np.testing.assert_array_equal(batch.rewards[:, 0], np.arange(37, dtype=float))
        np.testing.assert_array_equal(batch.actions[:, 0], np.arange(37) % 4)

    def test_ring_wraps_around_without_growing_for_short_episodes(self):
        log = EpisodeLog(n_envs=1, capacity=4)
        for episode in range(20):
            for t in range(3):
                log.append(np.array([episode * 10 + t]), np.array([0]), np.array([1.0]))
            log.end(np.array([0]), np.array([False]))
            batch, _ = log.pop_pending()
            np.testing.assert_array_equal(batch.states[:, 0], episode * 10 + np.arange(3))
        assert log.capacity == 4

    def test_pending_episodes_survive_growth(self):
        # An episode pending (finished, not yet popped) must not be overwritten while another one runs long.
        log = EpisodeLog(n_envs=2, capacity=4)
        log.append(np.array([1, 50]), np.array([0, 0]), np.array([1.0, 0.0]))
        log.append(np.array([2, 51]), np.array([0, 0]), np.array([2.0, 0.0]))
        log.end(np.array([0]), np.array([False]))
        for t in range(2, 12):
            log.append(np.array([90, 50 + t]), np.array([0, 0]), np.array([0.0, 0.0]))
        log.end(np.array([1]), np.array([False]))
        batch, _ = log.pop_pending()
        assert batch.lengths.tolist() == [2, 12]
        np.testing.assert_array_equal(batch.states[:2, 0], [1, 2])
        np.testing.assert_array_equal(batch.rewards[:2, 0], [1.0, 2.0])
        np.testing.assert_array_equal(batch.states[:, 1], 50 + np.arange(12))

    def test_clear(self):
        log = EpisodeLog(n_envs=2, capacity=4)
        log.append(np.array([1, 2]), np.array([0, 0]), np.array([1.0, 1.0]))
        log.end(np.array([0]), np.array([False]))
        log.clear()
        assert log.n_pending == 0
        assert log.lengths().tolist() == [0, 0]


# ---------------------------------------------------------------------------------- state indexer
class TestStateIndexer:
    def test_discrete_with_start_offset(self):
        indexer = StateIndexer(spaces.Discrete(5, start=-2))
        assert indexer.n_states == 5
        states, vectorized = indexer.index(-2)
        assert states.tolist() == [0] and not vectorized
        states, vectorized = indexer.index(np.array([-2, 0, 2]))
        assert states.tolist() == [0, 2, 4] and vectorized
        assert indexer.index_batch(np.array([-1, 2])).tolist() == [1, 4]
        assert [indexer.observation(s) for s in range(5)] == [-2, -1, 0, 1, 2]
        for bad in (3, -3):
            with pytest.raises(ValueError, match="outside"):
                indexer.index(bad)

    def test_discrete_rejects_non_integers(self):
        indexer = StateIndexer(spaces.Discrete(4))
        for bad in (1.5, 2.0, True, np.array([1.0, 2.0])):  # predict takes observations, which are integers
            with pytest.raises(ValueError, match="integers"):
                indexer.index(bad)
        # a VecEnv's batch of integral floats is still states; 2.7 is not
        assert indexer.index_batch(np.array([2.0, 3.0])).tolist() == [2, 3]
        with pytest.raises(ValueError, match="not integers"):
            indexer.index_batch(np.array([2.7, 1.0]))
        with pytest.raises(ValueError, match="env 1 returned observation 4"):
            indexer.index_batch(np.array([0, 4]))

    def test_multidiscrete(self):
        indexer = StateIndexer(spaces.MultiDiscrete([3, 4]))
        assert indexer.n_states == 12
        states, vectorized = indexer.index(np.array([2, 3]))
        assert states.tolist() == [11] and not vectorized
        states, vectorized = indexer.index(np.array([[0, 0], [1, 2], [2, 3]]))
        assert states.tolist() == [0, 6, 11] and vectorized
        assert indexer.index_batch(np.array([[1, 2], [0, 3]])).tolist() == [6, 3]
        np.testing.assert_array_equal(indexer.observation(6), [1, 2])
        with pytest.raises(ValueError, match="outside"):
            indexer.index(np.array([3, 0]))
        with pytest.raises(ValueError, match="shape"):
            indexer.index(np.array([1, 2, 3]))

    def test_multidiscrete_with_start(self):
        space = spaces.MultiDiscrete([2, 3], start=[1, -1])
        indexer = StateIndexer(space)
        assert indexer.index(np.array([1, -1]))[0].tolist() == [0]
        assert indexer.index(np.array([2, 1]))[0].tolist() == [5]
        for s in range(indexer.n_states):
            obs = indexer.observation(s)
            assert space.contains(obs)
            assert indexer.index(obs)[0].tolist() == [s]

    def test_blackjack_tuple(self):
        space = spaces.Tuple((spaces.Discrete(32), spaces.Discrete(11), spaces.Discrete(2)))
        indexer = StateIndexer(space)
        assert indexer.n_states == 704
        states, vectorized = indexer.index((14, 5, 0))
        assert states.tolist() == [14 * 22 + 5 * 2 + 0] and not vectorized
        batch = (np.array([14, 21]), np.array([5, 10]), np.array([0, 1]))
        states, vectorized = indexer.index(batch)
        assert states.tolist() == [318, 21 * 22 + 10 * 2 + 1] and vectorized
        np.testing.assert_array_equal(indexer.index_batch(batch), states)
        states, vectorized = indexer.index(np.array([[14, 5, 0], [21, 10, 1]]))
        assert states.tolist() == [318, 483] and vectorized
        assert indexer.observation(318) == (14, 5, 0)
        with pytest.raises(ValueError, match="outside"):
            indexer.index((32, 5, 0))
        with pytest.raises(ValueError, match="does not fit"):
            indexer.index((14, 5))

    def test_index_is_a_bijection(self):
        space = spaces.Tuple((spaces.Discrete(3, start=1), spaces.Discrete(2), spaces.Discrete(4, start=-2)))
        indexer = StateIndexer(space)
        seen = set()
        for obs in itertools.product(range(1, 4), range(2), range(-2, 2)):
            s = int(indexer.index(obs)[0][0])
            assert indexer.observation(s) == obs
            seen.add(s)
        assert seen == set(range(indexer.n_states)) and indexer.n_states == 24

    @pytest.mark.parametrize(
        "space, name",
        [
            (spaces.Box(-1.0, 1.0, shape=(2,)), "Box"),
            (spaces.Dict({"a": spaces.Discrete(2)}), "Dict"),
            (spaces.Tuple((spaces.Discrete(2), spaces.Box(0.0, 1.0, shape=(1,)))), "Box"),
            (spaces.MultiDiscrete([[2, 3], [4, 5]]), "MultiDiscrete"),
            (spaces.MultiBinary(3), "MultiBinary"),
            (spaces.Tuple(()), "Tuple"),
        ],
    )
    def test_unsupported_observation_spaces(self, space, name):
        with pytest.raises(ValueError, match=name):
            StateIndexer(space)
        with pytest.raises(ValueError, match=name):
            check_tabular_spaces(space, spaces.Discrete(2))

    def test_check_tabular_spaces_actions(self):
        check_tabular_spaces(spaces.Discrete(3), spaces.Discrete(2, start=1))
        with pytest.raises(ValueError, match="Box"):
            check_tabular_spaces(spaces.Discrete(3), spaces.Box(-1.0, 1.0, shape=(1,)))
        with pytest.raises(ValueError, match="MultiDiscrete"):
            check_tabular_spaces(spaces.Discrete(3), spaces.MultiDiscrete([2, 2]))
