"""`sb3_mc.MonteCarloControl`'s updates worked out by hand: first and every visit, the averaging modes and recency,
switch_margin, truncated episodes, ties, and the warning when exploring starts cannot explore (worlds: see
mc_control_helpers.py)."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from mc_control_helpers import DOWN, LEFT, RIGHT, UP, corridor_env, make_model, start_from_up
from world_facts import CORRIDOR

from envs import GridWorldEnv, GridWorldVecEnv
from sb3_mc import ExploringStarts, MonteCarloControl
from sb3_mc.common.averaging import auto_recency
from sb3_mc.common.episode_log import EpisodeBatch


def test_train_first_visit_vs_every_visit_by_hand():
    # One episode: (8, RIGHT, r=1), (9, LEFT, r=2), (8, RIGHT, r=4); gamma 0.5 gives G = 3, 4, 4.
    # A second episode of one step: (4, UP, r=-1); its padding must not touch (0, UP).
    batch = EpisodeBatch(
        states=np.array([[8, 4], [9, 0], [8, 0]]),
        actions=np.array([[RIGHT, UP], [LEFT, UP], [RIGHT, UP]]),
        rewards=np.array([[1.0, -1.0], [2.0, 0.0], [4.0, 0.0]]),
        valid=np.array([[True, True], [True, False], [True, False]]),
        lengths=np.array([3, 1]),
        envs=np.array([0, 1]),
    )
    first = start_from_up(make_model(GridWorldVecEnv(2), gamma=0.5, first_visit=True))
    first._train(batch)
    assert first.q_table[8, RIGHT] == 3.0 and first.visit_counts[8, RIGHT] == 1
    assert first.q_table[9, LEFT] == 4.0 and first.visit_counts[9, LEFT] == 1
    assert first.q_table[4, UP] == -1.0 and first.visit_counts[4, UP] == 1
    assert first.visit_counts.sum() == 3 and first.visit_counts[0].sum() == 0
    every = make_model(GridWorldVecEnv(2), gamma=0.5, first_visit=False)
    every._train(batch)
    assert every.q_table[8, RIGHT] == 3.5 and every.visit_counts[8, RIGHT] == 2
    assert every.q_table[9, LEFT] == 4.0 and every.visit_counts.sum() == 4
    # policy improvement in the touched states: 8 -> RIGHT, 9 -> LEFT, 4 -> away from UP (to the best untried)
    assert first.greedy_policy[8] == RIGHT and first.greedy_policy[9] == LEFT and first.greedy_policy[4] == RIGHT
    assert first.greedy_policy[0] == UP  # untouched


def one_step_batch(state: int, action: int, reward: float) -> EpisodeBatch:
    return EpisodeBatch(
        states=np.array([[state]]),
        actions=np.array([[action]]),
        rewards=np.array([[reward]]),
        valid=np.array([[True]]),
        lengths=np.array([1]),
        envs=np.array([0]),
    )


TIMES = (1, 2, 3, 4)


@pytest.mark.parametrize(
    "kwargs, expected",
    [
        ({"recency": 0}, 3.0),  # the plain mean of 1, 2, 3, 6
        # returns at episodes t = 1, 2, 3, 4 weigh tau**2, tau = t / (1 + t / H), H = 600 x 48 pairs / 2: ~1, 4, 9, 16
        ({"recency": 2}, float(np.average([1, 2, 3, 6], weights=[max(t / (1 + t / 14400), 1) ** 2 for t in TIMES]))),
        ({"alpha": 0.5}, 0.5 * 6 + 0.25 * 3 + 0.125 * 2 + 0.0625 * 1),
    ],
)
def test_averaging_modes_by_hand(kwargs, expected):
    model = make_model(GridWorldVecEnv(1), **kwargs)
    for episode, g in enumerate((1.0, 2.0, 3.0, 6.0), start=1):
        model._episodes_seen = episode
        model._train(one_step_batch(8, RIGHT, g))
    assert model.q_table[8, RIGHT] == pytest.approx(expected, abs=1e-12)
    assert model.visit_counts[8, RIGHT] == 4


def test_recency_weights_level_off_after_the_horizon():
    # Far past H = 600 episodes x 48 pairs / 10, returns weigh (almost) alike: the estimate becomes a plain mean.
    model = make_model(GridWorldVecEnv(1), recency=10)
    assert model.recency_in_use == 10
    for episode, g in zip((10**9, 2 * 10**9, 3 * 10**9), (1.0, 2.0, 6.0), strict=True):
        model._episodes_seen = episode
        model._train(one_step_batch(8, RIGHT, g))
    assert model.q_table[8, RIGHT] == pytest.approx(3.0, rel=1e-4)
    early = make_model(GridWorldVecEnv(1), recency=10)
    for episode, g in zip((1, 2, 3), (1.0, 2.0, 6.0), strict=True):
        early._episodes_seen = episode
        early._train(one_step_batch(8, RIGHT, g))
    assert early.q_table[8, RIGHT] == pytest.approx((1 + 2 * 2**10 + 6 * 3**10) / (1 + 2**10 + 3**10), rel=1e-2)


@pytest.mark.parametrize("pairs, expected", [(1, 3), (48, 3), (400, 5), (1408, 6), (3600, 7), (40_000, 9), (10**7, 10)])
def test_auto_recency_grows_with_the_state_action_pairs(pairs, expected):
    assert auto_recency(pairs) == expected


def test_recency_auto_is_the_default_and_resolved_from_the_env(tmp_path):
    small = make_model(GridWorldVecEnv(1))
    assert small.recency == "auto" and small.recency_in_use == 3 and small._clock.recency == 3
    layout = {"rows": 100, "cols": 100, "terminals": {(0, 99): 1.0}, "start": (99, 0)}
    big = make_model(GridWorldVecEnv(1, **layout))
    assert big.recency_in_use == 9 and big._clock.recency == 9
    assert big._clock_time() == pytest.approx(1.0 / (1.0 + 1.0 / (600 * 40_000 / 9)))
    big.learn(2000)
    big.save(tmp_path / "big.zip")
    loaded = MonteCarloControl.load(tmp_path / "big.zip", env=GridWorldVecEnv(1, **layout))
    assert loaded.recency == "auto" and loaded.recency_in_use == 9 and loaded._clock.recency == 9
    loaded.recency = 4  # set later, as RL Zoo's -params does: the next learn weighs with it
    loaded.learn(10, reset_num_timesteps=False)
    assert loaded._clock.recency == 4


@pytest.mark.parametrize("recency", ["fast", "AUTO", 2.5])
def test_recency_must_be_an_integer_or_auto(recency):
    with pytest.raises(ValueError, match=r"recency must be an integer from 0 .* to 20 or 'auto'"):
        make_model(GridWorldVecEnv(1), recency=recency)


def test_switch_margin():
    model = start_from_up(make_model(GridWorldVecEnv(1), switch_margin=1.0, recency=0))
    model._train(one_step_batch(8, RIGHT, 0.5))
    assert model.greedy_policy[8] == UP  # 0.5 better than UP's 0, not by more than the margin
    model._train(one_step_batch(8, LEFT, 3.0))
    assert model.greedy_policy[8] == LEFT
    plain = start_from_up(make_model(GridWorldVecEnv(1), switch_margin=0.0))
    plain._train(one_step_batch(8, RIGHT, 0.5))
    assert plain.greedy_policy[8] == RIGHT


# Episodes of the corridor with a 20-step limit, greedy from "UP everywhere", untried actions in the order
# UP > RIGHT > DOWN > LEFT (`start_from_up`):
#   1: (0, UP) x 20                 -> Q(0, UP) = -5 < the untried: 0 turns RIGHT
#   2: (0, RIGHT), (1, UP) x 19     -> Q(0, RIGHT) = -5: 0 turns DOWN; 1 turns RIGHT
#   3: (0, DOWN) x 20               -> 0 turns LEFT
#   4: (0, LEFT) x 20               -> all four Q(0, .) equal -5 (first visit): a tie, broken at random
# All four are cut by the time limit: learn(80) is exactly these four episodes.
FIRST_VISIT_COUNTS = {(0, UP): 1, (0, RIGHT): 1, (1, UP): 1, (0, DOWN): 1, (0, LEFT): 1}


EVERY_VISIT_COUNTS = {(0, UP): 20, (0, RIGHT): 1, (1, UP): 19, (0, DOWN): 20, (0, LEFT): 20}


def counts_as_dict(model: MonteCarloControl) -> dict:
    rows, cols = np.nonzero(model.visit_counts)
    return {(int(s), int(a)): int(model.visit_counts[s, a]) for s, a in zip(rows, cols, strict=True)}


@pytest.mark.parametrize("first_visit", [True, False])
def test_truncated_episodes_are_learnt_from(first_visit):
    env = corridor_env()
    model = make_model(
        env, exploring_starts=False, first_visit=first_visit, episodes_per_update=1, cut_loops=False, seed=0
    )  # the loops stepped to the limit (cut_loops, tests/test_greedy_loops.py, ends them where they close)
    start_from_up(model)
    assert model.learn_from_truncated is True  # the default
    model.learn(80)
    assert model._episode_num == 4
    assert counts_as_dict(model) == (FIRST_VISIT_COUNTS if first_visit else EVERY_VISIT_COUNTS)
    if first_visit:
        assert model.q_table[0].tolist() == [-5.0, -5.0, -5.0, -5.0]
        assert model.q_table[1, UP] == -4.75
    else:
        assert model.q_table[0].tolist() == [-2.625, -5.0, -2.625, -2.625]
        assert model.q_table[1, UP] == pytest.approx(-2.5)
        assert model.greedy_policy[0] in (UP, DOWN, LEFT)  # the three tied best
    assert model.greedy_policy[1] == RIGHT


def test_exact_ties_are_broken_at_random_and_reproducibly():
    # After the four corridor episodes all of Q(0, .) tie at -5: the tie is redrawn at every update of state 0,
    # from the algorithm's seeded generator.
    def tie_breaks(seed: int) -> list[int]:
        model = make_model(corridor_env(), exploring_starts=False, episodes_per_update=1, cut_loops=False, seed=seed)
        start_from_up(model)
        model.learn(80)
        picks = []
        for _ in range(40):
            model._train(one_step_batch(0, int(model.greedy_policy[0]), -5.0))  # keeps all four tied at -5
            picks.append(int(model.greedy_policy[0]))
        return picks

    picks = tie_breaks(0)
    assert set(picks) == {UP, RIGHT, DOWN, LEFT}  # every tied action gets its turn
    assert tie_breaks(0) == picks  # the same seed breaks the ties alike
    assert tie_breaks(1) != picks


def test_initial_greedy_policy_is_random_and_seeded():
    first = make_model(GridWorldVecEnv(1, rows=6, cols=6, terminals={(0, 5): 1.0}), seed=3).greedy_policy.copy()
    again = make_model(GridWorldVecEnv(1, rows=6, cols=6, terminals={(0, 5): 1.0}), seed=3).greedy_policy
    other = make_model(GridWorldVecEnv(1, rows=6, cols=6, terminals={(0, 5): 1.0}), seed=4).greedy_policy
    np.testing.assert_array_equal(first, again)
    assert not np.array_equal(first, other)
    assert set(first.tolist()) == {UP, RIGHT, DOWN, LEFT}  # no action favoured before any return


def test_truncated_episodes_are_ignored_when_asked():
    model = make_model(
        corridor_env(), exploring_starts=False, learn_from_truncated=False, episodes_per_update=1, cut_loops=False
    )
    start_from_up(model)
    model.learn(100)
    assert model._episode_num == 5
    assert model.visit_counts.sum() == 0
    assert not model.visit_counts.any()
    assert model.greedy_policy.tolist() == [UP, UP, UP]


def test_terminated_episodes_count_even_without_learning_from_truncated():
    # The same corridor with exploring starts: some episodes reach the +1 cell and are learnt from.
    env = gym.make("GridWorld-v0", max_episode_steps=20, exploring_starts=True, **CORRIDOR)
    model = make_model(env, exploring_starts=True, learn_from_truncated=False, seed=0)
    model.learn(400)
    assert model.visit_counts.sum() > 0
    assert model.q_table[1, RIGHT] == 1.0  # every return of (1, RIGHT) is the terminal's +1


def test_env_without_time_limit_does_not_hang():
    env = GridWorldEnv(**CORRIDOR)  # no TimeLimit: the greedy "UP" loops forever
    model = make_model(env, exploring_starts=False, epsilon=0.0, max_episode_steps=50, cut_loops=False, seed=0)
    start_from_up(model)
    with pytest.warns(UserWarning, match="without ending") as record:
        model.learn(300)
    assert sum("without ending" in str(w.message) for w in record) == 1
    assert model.num_timesteps == 300
    assert model.visit_counts.sum() > 0
    assert model.visit_counts[0, UP] == 1  # the first 50 steps, learnt from as one truncated episode
    assert model.q_table[0, UP] == pytest.approx(-0.25 * 50)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        model.learn(300, reset_num_timesteps=False)  # warned once per model, not per learn()


def test_warns_once_when_the_env_always_starts_in_the_same_state():
    model = make_model(gym.make("FrozenLake-v1"), exploring_starts=True, seed=0)
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        model.learn(200)
        model.learn(200)
    messages = [str(w.message) for w in record if "same state" in str(w.message)]
    assert len(messages) == 1
    assert "ExploringStarts" in messages[0]


@pytest.mark.parametrize(
    "env_factory",
    [
        lambda: "FrozenLake-v1",  # the id gets the ExploringStarts wrapper
        lambda: ExploringStarts(gym.make("FrozenLake-v1")),
        lambda: GridWorldVecEnv(2, exploring_starts=True),
    ],
    ids=["id", "wrapper", "grid-vec-env"],
)
def test_no_warning_when_starts_are_random(env_factory):
    model = make_model(env_factory(), exploring_starts=True, seed=0)
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        model.learn(200)
    assert not [w for w in record if "same state" in str(w.message)]


def test_no_warning_without_exploring_starts():
    model = make_model(gym.make("FrozenLake-v1"), exploring_starts=False, epsilon=0.1, seed=0)
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        model.learn(200)
    assert not [w for w in record if "same state" in str(w.message)]


def test_id_with_exploring_starts_uses_the_wrapper():
    model = make_model("FrozenLake-v1", exploring_starts=True)
    assert model.env.env_is_wrapped(ExploringStarts) == [True]
    plain = make_model("FrozenLake-v1", exploring_starts=False, epsilon=0.1)
    assert plain.env.env_is_wrapped(ExploringStarts) == [False]
