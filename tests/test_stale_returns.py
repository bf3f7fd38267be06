"""MonteCarloControl's refresh rule (refresh_returns): the pairs leading into a state whose greedy action has just
risen keep at most refresh_returns fresh returns' weight (sb3_mc.mc_control.stale_returns)."""

from __future__ import annotations

import numpy as np
import pytest
from mc_control_helpers import FREE_4X3, make_model

from envs import GridWorldEnv, GridWorldVecEnv
from sb3_mc import MonteCarloControl, dp
from sb3_mc.common.episode_log import EpisodeBatch
from sb3_mc.common.hyperparameters import HyperparameterError
from sb3_mc.mc_control.racing_starts import RacingStarts
from sb3_mc.mc_control.stale_returns import StaleReturns

N_ACTIONS = 4


def batch(*episodes: list[tuple[int, int]]) -> tuple[EpisodeBatch, np.ndarray, np.ndarray]:
    """A batch of episodes of (state, action) steps, its keys and a mask of every valid step."""
    longest = max(len(steps) for steps in episodes)
    states = np.zeros((longest, len(episodes)), dtype=np.int64)
    actions = np.zeros_like(states)
    valid = np.zeros(states.shape, dtype=bool)
    for k, steps in enumerate(episodes):
        for t, (state, action) in enumerate(steps):
            states[t, k], actions[t, k], valid[t, k] = state, action, True
    lengths = valid.sum(axis=0)
    rewards = np.zeros(states.shape, dtype=np.float32)
    made = EpisodeBatch(states, actions, rewards, valid, lengths, np.arange(len(episodes)))
    return made, states * N_ACTIONS + actions, valid.copy()


def test_the_pairs_seen_to_lead_into_a_state_are_stale_when_it_rises_by_more_than_the_gain():
    stale = StaleReturns(n_states=5, n_actions=N_ACTIONS, returns=10, gain=0.1)
    steps, keys, _ = batch([(0, 1), (1, 2), (2, 0)], [(3, 3), (1, 0)], [(4, 2), (1, 2)])
    stale.observe(steps, keys)
    stale.observe(steps, keys)  # the same steps again: no new edges
    into = {1: [0 * N_ACTIONS + 1, 3 * N_ACTIONS + 3, 4 * N_ACTIONS + 2], 2: [1 * N_ACTIONS + 2]}
    expected = sorted(next_state * 5 * N_ACTIONS + pair for next_state, pairs in into.items() for pair in pairs)
    np.testing.assert_array_equal(stale.edges, expected)
    q = np.zeros((5, N_ACTIONS))
    q[1] = [0.0, 0.05, 0.3, 0.0]  # state 1: from action 1 to 2, up 0.25; state 2: from 0 to 3, up 0.05 only
    q[2] = [0.0, 0.0, 0.0, 0.05]
    np.testing.assert_array_equal(stale.stale(np.array([1, 2]), np.array([1, 0]), np.array([2, 3]), q), into[1])
    q[2] = [0.25, 0.0, 0.0, 0.05]  # state 2 now from action 3 to 0, up 0.2: the pair (1, 2) before it
    np.testing.assert_array_equal(stale.stale(np.array([2]), np.array([3]), np.array([0]), q), into[2])
    assert stale.caps == 4
    assert stale.stale(np.array([0, 3]), np.array([0, 0]), np.array([1, 1]), q).size == 0  # no rise


def test_a_step_in_place_and_the_last_step_lead_nowhere():
    stale = StaleReturns(n_states=3, n_actions=N_ACTIONS, returns=10, gain=0.0)
    steps, keys, _ = batch([(0, 2), (0, 3), (1, 0), (2, 1)])  # (0, 2) stays in 0; (2, 1) ends the episode
    stale.observe(steps, keys)
    np.testing.assert_array_equal(stale.edges, [1 * 3 * N_ACTIONS + 3, 2 * 3 * N_ACTIONS + 4])


def control(refresh_returns: int | None, seed: int = 0) -> MonteCarloControl:
    env = GridWorldVecEnv(64, seed=seed, exploring_starts=True)
    return MonteCarloControl("TabularPolicy", env, gamma=0.999, seed=seed, refresh_returns=refresh_returns)


def test_a_cap_that_never_binds_learns_exactly_what_no_refresh_learns():
    plain, unbound = control(None), control(10**15)
    for m in (plain, unbound):
        m.learn(100_000)
    assert unbound._refresh is not None and unbound._refresh.caps > 0  # pairs were stale, their weights kept
    np.testing.assert_array_equal(unbound.q_table, plain.q_table)
    np.testing.assert_array_equal(unbound._w_flat, plain._w_flat)


def test_the_pairs_before_a_risen_state_keep_the_weight_of_refresh_returns_fresh_returns():
    model = control(3)
    model.learn(200_000)
    refresh = model._refresh
    assert refresh is not None and model._clock is not None
    # top row: cell 1 RIGHT leads into cell 2 (seen by now); make cell 2's greedy action rise in this update
    right, up = 1, 0
    pair, elsewhere = 1 * N_ACTIONS + right, 0 * N_ACTIONS + right
    assert 2 * model.n_states * N_ACTIONS + pair in refresh.edges
    steps, _, _ = batch([(2, up)], [(2, up)])
    old = model.greedy_policy[2]
    model._q[2] = [0.0, 0.0, 0.0, 0.0]
    model._q[2, old], model._w_flat[2 * N_ACTIONS : 3 * N_ACTIONS] = -1.0, 1.0  # so that UP's returns take over
    steps.rewards[0, :] = 1.0
    weights = model._w_flat.copy()
    weight = model._clock.weight(model._episodes_seen, [])
    assert weights[pair] > 3 * weight and weights[elsewhere] > 3 * weight
    model._train(steps)  # the update of a learn call, on these two episodes
    assert model.greedy_policy[2] == up
    assert model._w_flat[pair] == pytest.approx(3 * weight, rel=1e-12)  # capped
    assert model._w_flat[elsewhere] == weights[elsewhere]  # (0, RIGHT) leads into cell 1, not 2


def test_with_refresh_the_4x3_world_is_learnt_to_its_optimal_policy():
    model = control(1000, seed=1)
    model.learn(300_000)
    assert model._refresh is not None and model._refresh.caps > 0
    optimal = dp.value_iteration(GridWorldEnv(), gamma=0.999)
    np.testing.assert_array_equal(model.greedy_policy[FREE_4X3], optimal.policy[FREE_4X3])


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"refresh_returns": 0}, r"refresh_returns must be"),
        ({"refresh_returns": 2.5}, r"refresh_returns must be"),
        ({"refresh_gain": -0.1}, r"refresh_gain must be a finite number >= 0, got -0.1"),
        (
            {"refresh_returns": 100, "alpha": 0.1},
            r"refresh_returns caps the weights of sample averages, and alpha=0.1 averages with a constant step size",
        ),
    ],
)
def test_bad_refresh_settings_are_refused_at_construction(kwargs, message):
    with pytest.raises(HyperparameterError, match=message):
        make_model(GridWorldVecEnv(2), **kwargs)


def test_the_refresh_record_is_saved_loaded_and_kept_across_learn_calls(tmp_path):
    model = control(1000)
    model.learn(20_000)
    record = model._refresh
    assert record is not None and record.edges.size > 0
    model.learn(2_000, reset_num_timesteps=False)
    assert model._refresh is record
    model.save(tmp_path / "refresh")
    loaded = MonteCarloControl.load(tmp_path / "refresh", env=GridWorldVecEnv(64, seed=0, exploring_starts=True))
    assert loaded.refresh_returns == 1000 and loaded.refresh_gain == 0.003
    assert loaded._refresh is not None
    np.testing.assert_array_equal(loaded._refresh.edges, record.edges)


def test_racing_statistics_of_a_stale_pair_are_scaled_to_the_cap_and_keep_their_mean_and_variance():
    racing = RacingStarts(n_states=2, n_actions=2, start_states=np.array([0, 1]))
    keys = np.array([0, 0, 0, 0, 1, 3])
    racing.record(keys, np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0]), weight=2.0)
    variances, returns_in = racing._variances()
    racing.cap(np.array([0, 1]), limit=4.0)  # pair 0 holds weight 8: halved; pair 1 holds 2, under the limit
    capped_variances, capped_returns = racing._variances()
    assert racing.weights[0] == 4.0 and racing.weights[1] == 2.0
    assert racing.weighted_sums[0] / racing.weights[0] == pytest.approx(2.5)  # the mean stays
    assert capped_variances[0] == pytest.approx(variances[0]) == pytest.approx(1.25)
    assert capped_returns[0] == pytest.approx(returns_in[0]) == pytest.approx(4.0)  # weights all equal: n stays 4
    np.testing.assert_array_equal(racing.counts, [4, 1, 0, 1])
