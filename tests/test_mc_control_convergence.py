"""`sb3_mc.MonteCarloControl` learning whole worlds (the 4x3 world, FrozenLake, Blackjack), states never visited,
and when learning happens with many envs (worlds: see mc_control_helpers.py)."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from mc_control_helpers import FREE_4X3, make_model
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor

from envs import GridWorldEnv, GridWorldVecEnv
from envs.blackjack_vec_env import BlackjackVecEnv
from sb3_mc import ExploringStarts, MonteCarloControl, dp
from sb3_mc import blackjack_model as bm
from sb3_mc.common.episode_log import EpisodeLog
from sb3_mc.common.tabular_algorithm import update_rule


@pytest.fixture(scope="module")
def converged_4x3() -> MonteCarloControl:
    model = make_model(GridWorldVecEnv(64, seed=0, exploring_starts=True), gamma=0.999, seed=0)
    return model.learn(1_500_000)


def test_4x3_reaches_the_optimal_policy(converged_4x3):
    optimal = dp.value_iteration(GridWorldEnv(), gamma=0.999)
    assert optimal.policy[FREE_4X3].tolist() == [1, 1, 1, 0, 0, 0, 3, 3, 3]  # > > > / ^ ^ / ^ < < <
    np.testing.assert_array_equal(converged_4x3.greedy_policy[FREE_4X3], optimal.policy[FREE_4X3])
    # the greedy actions' Q estimates are close to Q*
    greedy_q = converged_4x3.q_table[FREE_4X3, converged_4x3.greedy_policy[FREE_4X3]]
    np.testing.assert_allclose(greedy_q, optimal.V[FREE_4X3], atol=0.05)


@pytest.mark.filterwarnings("ignore:Evaluation environment is not wrapped")  # GridWorldVecEnv reports episodes
def test_evaluate_policy_after_convergence(converged_4x3):
    eval_env = Monitor(gym.make("GridWorld4x3-v0"))
    eval_env.reset(seed=0)
    mean, std = evaluate_policy(converged_4x3, eval_env, n_eval_episodes=200, deterministic=True)
    assert mean > 0.6  # the optimal policy's expected return from the start is 0.745
    vec_mean, _ = evaluate_policy(converged_4x3, GridWorldVecEnv(8, seed=1), n_eval_episodes=200)
    assert vec_mean > 0.6


def test_frozen_lake_converges():
    # Exploring starts alone are slow here (gamma = 1, long episodes, ties at state 0); a little epsilon helps.
    env = make_vec_env("FrozenLake-v1", n_envs=32, seed=1, wrapper_class=ExploringStarts)
    model = make_model(env, gamma=1.0, epsilon=0.1, seed=1)
    model.learn(200_000)
    base = gym.make("FrozenLake-v1").unwrapped
    optimum = dp.value_iteration(base, gamma=1.0).V[0]
    assert optimum == pytest.approx(0.8235, abs=1e-4)
    value = dp.policy_evaluation(base, model.greedy_policy, gamma=1.0)[0]
    assert value > optimum - 0.05


def test_blackjack_exploring_starts_give_a_policy_good_on_the_env_s_own_deal():
    # Exploring starts over every hand the player can face (hard 4-21, soft 12-21): the greedy policy is judged
    # exactly on Blackjack-v1's own deal and rules (sab=True, as gym.make has it), where a policy that never saw
    # the hands of 4-11 would stick on them and lose about 0.135 a hand.
    model = make_model(BlackjackVecEnv(512, seed=0, exploring_starts=True), gamma=1.0, seed=0)
    model.learn(1_000_000)
    optimum = bm.policy_start_value(bm.FIGURE_5_2_POLICY, bm.Rules(sab=True))
    assert optimum == pytest.approx(-0.0431, abs=1e-4)
    learned = bm.policy_start_value(model.greedy_policy, bm.Rules(sab=True))
    assert learned > optimum - 0.01  # measured: within 0.002 on seeds 0-4
    assert bm.figure_5_2_agreement(model.greedy_policy) >= 0.9  # Sutton & Barto's Figure 5.2; measured 0.97-0.99
    hands = [bm.state_index(*hand) for hand in bm.reachable_states()]
    assert model.visited[hands].all()
    # Q(stick) does not depend on the policy: it matches the exact values closely on average
    exact = dp.policy_iteration(bm.blackjack_tabular_model()).Q
    errors = model.q_table[hands, bm.STICK] - exact[hands, bm.STICK]
    assert abs(np.mean(errors)) < 0.02 and np.max(np.abs(errors)) < 0.2


def test_blackjack_real_env_covers_every_hand():
    model = make_model("Blackjack-v1", gamma=1.0, seed=0)  # the id gets ExploringStarts
    assert model.env.env_is_wrapped(ExploringStarts) == [True]
    model.learn(20_000)
    hands = [bm.state_index(*hand) for hand in bm.reachable_states()]
    assert model.visited[hands].all()  # all 280 hands were played, the low sums 4-11 included
    assert model.visit_counts.sum() == model.visit_counts[hands].sum()  # and nothing that cannot occur
    # 20k steps already beat the policy that never saw the low sums (-0.135), measured -0.066 to -0.081
    assert bm.policy_start_value(model.greedy_policy, bm.Rules(sab=True)) > -0.11
    exact = dp.policy_iteration(bm.blackjack_tabular_model()).Q
    seen = [s for s in hands if model.visit_counts[s, bm.STICK]]
    errors = model.q_table[seen, bm.STICK] - exact[seen, bm.STICK]
    assert abs(np.average(errors, weights=model.visit_counts[seen, bm.STICK])) < 0.05  # real env = exact model
    assert np.all(model.greedy_policy[[bm.state_index(21, d, a) for d in range(1, 11) for a in (0, 1)]] == 0)


def test_states_never_visited_are_visible_and_predict_says_so_once():
    model = make_model(gym.make("FrozenLake-v1"), exploring_starts=False, epsilon=0.0, seed=0)
    assert not model.visited.any()
    model.learn(300)
    visited = model.visited
    assert visited.shape == (16,) and visited.dtype == np.bool_
    np.testing.assert_array_equal(visited, model.visit_counts.sum(axis=1) > 0)
    unvisited = int(np.flatnonzero(~visited)[0])
    expected = rf"state {unvisited} \(index {unvisited}\), which training never visited"
    with pytest.warns(UserWarning, match=expected) as record:
        action, _ = model.predict(unvisited, deterministic=True)
    assert action == model.greedy_policy[unvisited]  # it still answers, with the greedy table's guess
    assert "model.visited" in str(record[0].message)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        model.predict(np.flatnonzero(~visited), deterministic=True)  # once per model
    fresh = make_model(gym.make("FrozenLake-v1"), exploring_starts=False, epsilon=0.1, seed=0)
    fresh.learn(2_000)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        fresh.predict(np.flatnonzero(fresh.visited), deterministic=True)  # visited states: no warning


class FlushRecorder(MonteCarloControl):
    """Records (pending episodes, their steps, step of the log, step due) at every update."""

    def _flush(self) -> None:
        log = self._log
        if log is not None and log.n_pending:
            self.flushes.append((log.n_pending, log.pending_steps, log.t, log.due))
        super()._flush()


def updates(n_envs: int, steps: int, **kwargs) -> list[tuple[int, int, int, int | None]]:
    """The updates of a run from scratch on an open 10x10 grid (early on its greedy policies loop for long)."""
    world = {"rows": 10, "cols": 10, "terminals": {(0, 9): 1.0}, "start": (9, 0), "step_reward": -0.04}
    env = GridWorldVecEnv(n_envs, seed=0, exploring_starts=True, **world)
    model = FlushRecorder("TabularPolicy", env, seed=0, **kwargs)
    model.flushes = []
    model.learn(steps)
    return model.flushes[:-1]  # the last is the flush at the end of learn, whatever its size


def test_up_to_64_envs_learning_waits_for_16_episodes_or_1024_steps():
    flushes = updates(64, 1_000_000)
    assert all(episodes >= 16 or steps >= 1024 for episodes, steps, _, _ in flushes)
    assert all(due is None for *_, due in flushes)
    assert any(episodes < 16 for episodes, *_ in flushes), "the step limit never applied: the test shows nothing"
    assert any(steps < 1024 for _, steps, *_ in flushes), "the episode count never applied: the test shows nothing"


def test_with_more_envs_learning_waits_for_a_quarter_of_them_or_a_quarter_of_an_episode():
    flushes = updates(256, 1_000_000)
    by_count = [f for f in flushes if f[0] >= 64]
    by_wait = [f for f in flushes if f[0] < 64]
    assert by_count and by_wait, "one of the two limits never applied: the test shows nothing"
    assert all(t == due for _, _, t, due in by_wait), "an update came later or earlier than the wait allows"
    assert all(due is None or t <= due for _, _, t, due in by_count)  # at due: both limits on the same step
    # updates that waited for 64 episodes although these held far more than 1024 steps: no step limit
    assert any(steps > 4 * 1024 for _, steps, _, _ in by_count)


def test_an_explicit_episodes_per_update_is_kept_with_many_envs():
    flushes = updates(256, 300_000, episodes_per_update=8)
    assert min(episodes for episodes, *_ in flushes) >= 8
    assert any(episodes < 64 for episodes, *_ in flushes) and all(due is None for *_, due in flushes)


def test_the_wait_is_a_quarter_of_the_first_pending_episodes_mean_length():
    log = EpisodeLog(3)
    log.wait_fraction = 0.25
    for _ in range(10):
        log.append(np.zeros(3, dtype=np.int64), np.zeros(3, dtype=np.int32), np.zeros(3, dtype=np.float32))
    log.start[:] = [0, 2, 4]  # episodes of 10, 8 and 6 steps so far
    log.end(np.array([0, 1]), np.zeros(2, dtype=bool))  # mean length 9: due after int(2.25) = 2 steps
    assert log.due == 12
    log.end(np.array([2]), np.zeros(1, dtype=bool))  # a later episode does not move it
    assert log.due == 12
    log.pop_pending()
    assert log.due is None
    log.end(np.array([0]), np.zeros(1, dtype=bool))  # an episode of no steps still waits one step
    assert log.due == 11


@pytest.mark.parametrize(
    "episodes_per_update, n_envs, rule",
    [
        (None, 1, (16, 1024, None)),
        (None, 64, (16, 1024, None)),
        (None, 100, (25, None, 0.25)),
        (None, 256, (64, None, 0.25)),
        (None, 4096, (64, None, 0.25)),
        (1, 256, (1, None, None)),
        (500, 8, (500, None, None)),
    ],
)
def test_update_rule(episodes_per_update, n_envs, rule):
    assert update_rule(episodes_per_update, n_envs) == rule
