"""Tests of `sb3_mc.OffPolicyMonteCarloControl` (Sutton & Barto 5.7), modelled on those of MonteCarloControl.

The weights are checked against a plain per-step implementation of the textbook's loop on the same episodes,
the behaviour probabilities against those the algorithm acted with, and the SB3 side (learn, predict, save,
load, callbacks, logger, VecEnvs, seeds) as for MonteCarloControl. Worlds: the 4x3 world (cells 0 1 2 3(+1) /
4 # 6 7(-1) / 8 9 10 11, optimal policy > > > / ^ ^ / ^ < < <) and Blackjack judged exactly.
"""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from keeping_logger import KeepingLogger
from off_policy_control_helpers import make_model
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.utils import set_random_seed
from stable_baselines3.common.vec_env import DummyVecEnv

from envs import GridWorldEnv, GridWorldVecEnv
from envs.blackjack_vec_env import BlackjackVecEnv
from sb3_mc import TabularPolicy, dp
from sb3_mc import blackjack_model as bm
from sb3_mc.common.returns import discounted_returns
from sb3_mc.off_policy_control.behaviour_log import BehaviourBatch, BehaviourLog
from sb3_mc.off_policy_control.weights import importance_weights, tail_mask

UP, RIGHT, DOWN, LEFT = 0, 1, 2, 3
FREE_4X3 = [0, 1, 2, 4, 6, 8, 9, 10, 11]


class CountSteps(BaseCallback):
    def __init__(self, stop_at: int | None = None) -> None:
        super().__init__()
        self.calls = self.started = self.ended = 0
        self.stop_at = stop_at

    def _on_training_start(self) -> None:
        self.started += 1

    def _on_training_end(self) -> None:
        self.ended += 1

    def _on_step(self) -> bool:
        self.calls += 1
        return self.stop_at is None or self.calls < self.stop_at


class OptimalWatch(BaseCallback):
    """Stops training once the greedy policy equals the optimum in every free cell."""

    def __init__(self, optimal: np.ndarray) -> None:
        super().__init__()
        self.optimal = optimal[FREE_4X3]
        self.reached_at: int | None = None

    def _on_step(self) -> bool:
        if np.array_equal(self.model.greedy_policy[FREE_4X3], self.optimal):
            self.reached_at = self.model._episode_num
            return False
        return True


# ------------------------------------------------------------------------------ the textbook's loop
def textbook_update(q, c, n, pi, batch: BehaviourBatch, gamma: float, returns: np.ndarray | None = None):
    """Sutton & Barto's off-policy MC control loop, step by step, on copies of the tables.

    The target pi is the greedy table as it was before the batch, as the algorithm has it. G is the loop's
    `G <- gamma G + R`, or taken from `returns`. Also returns how many returns each entry got.
    """
    q, c, n = q.copy(), c.copy(), n.copy()
    returns_per_entry = np.zeros(q.shape, dtype=np.int64)
    for e in range(batch.lengths.size):
        g, w = 0.0, 1.0
        for t in range(int(batch.lengths[e]) - 1, -1, -1):
            s, a = int(batch.states[t, e]), int(batch.actions[t, e])
            g = gamma * g + batch.rewards[t, e] if returns is None else returns[t, e]
            c[s, a] += w
            q[s, a] += w / c[s, a] * (g - q[s, a])
            n[s, a] += 1
            returns_per_entry[s, a] += 1
            if a != pi[s]:
                break  # A_t is not what the greedy target takes
            w = w / batch.behaviour[t, e]
    return q, c, n, returns_per_entry


@pytest.mark.parametrize(
    "kwargs",
    [
        {"epsilon": 0.3},
        {"behaviour": "uniform", "first_visit": False},
        {"behaviour": "table"},
    ],
    ids=["epsilon_greedy", "uniform", "table"],
)
def test_weights_equal_the_textbook_loop_on_the_same_episodes(kwargs):
    kwargs = dict(kwargs)
    if kwargs.get("behaviour") == "table":
        table = np.random.default_rng(0).uniform(0.1, 1.0, size=(12, 4))
        kwargs["behaviour"] = table / table.sum(axis=1, keepdims=True)
    env = GridWorldVecEnv(16, seed=0, exploring_starts=True)
    model = make_model(env, gamma=0.9, recency=0, seed=0, **kwargs)  # recency=0: the textbook's plain average
    learn = model._train
    checked = {"batches": 0, "repeated": 0}

    def train(batch: BehaviourBatch) -> None:
        tables = (model.q_table, model.cumulative_weights, model.visit_counts, model.greedy_policy.copy())
        q, c, n, per_entry = textbook_update(*tables, batch, 0.9)
        # the same loop with the algorithm's returns (a scaled cumulative sum, which rounds otherwise than G <- gG + R)
        same_g, _, _, _ = textbook_update(*tables, batch, 0.9, discounted_returns(batch.rewards, 0.9))
        learn(batch)
        np.testing.assert_array_equal(model.cumulative_weights, c)  # exactly: the same weights, summed in order
        np.testing.assert_array_equal(model.visit_counts, n)
        once = per_entry <= 1
        np.testing.assert_array_equal(model.q_table[once], same_g[once])  # one return: exactly the loop's update
        np.testing.assert_allclose(model.q_table, q, rtol=1e-12, atol=1e-14)  # several: the same weighted mean
        checked["batches"] += 1
        checked["repeated"] += int((per_entry > 1).sum())

    model._train = train
    model.learn(30_000)
    assert checked["batches"] > 20 and checked["repeated"] > 20


def test_tail_and_weights_by_hand():
    # One episode of 4 steps, behaviour probabilities 0.5, 0.25, 0.8, 0.4; step 1 is not greedy (the table says UP
    # in state 9, the episode took RIGHT): the tail is steps 1-3, with W = 1/(0.4*0.8), 1/0.4, 1 (backwards).
    batch = BehaviourBatch(
        states=np.array([[8], [9], [10], [6]]),
        actions=np.array([[RIGHT], [RIGHT], [UP], [UP]]),
        rewards=np.array([[0.0], [0.0], [0.0], [1.0]]),
        valid=np.ones((4, 1), dtype=bool),
        lengths=np.array([4]),
        envs=np.array([0]),
        behaviour=np.array([[0.5], [0.25], [0.8], [0.4]]),
    )
    model = make_model(GridWorldVecEnv(1), gamma=1.0, recency=0, seed=0)
    model.greedy_policy[[8, 9, 10, 6]] = [RIGHT, UP, UP, UP]
    model.q_table[9] = [0.5, 0.0, 0.0, 0.0]
    model._train(batch)
    greedy = np.array([[True], [False], [True], [True]])
    np.testing.assert_array_equal(tail_mask(greedy, batch.valid).ravel(), [False, True, True, True])
    weights = importance_weights(batch.behaviour).ravel()
    assert weights.tolist() == [1 / 0.4 / 0.8 / 0.25, 1 / 0.4 / 0.8, 1 / 0.4, 1.0]  # W <- W / b, backwards
    assert model.visit_counts.sum() == 3 and model.visit_counts[8, RIGHT] == 0  # step 0 lies before the tail
    assert model.cumulative_weights[9, RIGHT] == 1 / 0.4 / 0.8 and model.cumulative_weights[6, UP] == 1.0
    assert model.q_table[9, RIGHT] == 1.0 and model.q_table[9, UP] == 0.5  # (9, RIGHT) is learnt, then the loop stops
    assert model.greedy_policy[9] == RIGHT  # the improvement after the batch


def test_padding_is_ignored_and_recency_scales_the_weights():
    # Two episodes that follow the greedy table throughout, the second shorter (padding past its end).
    batch = BehaviourBatch(
        states=np.array([[8, 4], [9, 0], [10, 0]]),
        actions=np.array([[RIGHT, UP], [RIGHT, UP], [UP, UP]]),
        rewards=np.array([[-0.04, 1.0], [-0.04, 0.0], [1.0, 0.0]]),
        valid=np.array([[True, True], [True, False], [True, False]]),
        lengths=np.array([3, 1]),
        envs=np.array([0, 1]),
        behaviour=np.array([[0.25, 0.25], [0.25, 1.0], [0.25, 1.0]]),
    )
    for recency, scale in ((0, 1.0), (2, 100.0)):
        model = make_model(GridWorldVecEnv(2), behaviour="uniform", recency=recency, seed=0)
        model.greedy_policy[[8, 9, 10, 4, 0]] = [RIGHT, RIGHT, UP, UP, LEFT]
        model._episodes_seen = 10  # the returns of this batch weigh 10**recency
        model._train(batch)
        assert model.visit_counts.sum() == 4 and model.visit_counts[0].sum() == 0
        assert model.cumulative_weights[8, RIGHT] == 16.0 * scale and model.cumulative_weights[4, UP] == scale
        assert model.q_table[8, RIGHT] == pytest.approx(0.92) and model.q_table[4, UP] == 1.0


# -------------------------------------------------------------------------- behaviour probabilities
def test_behaviour_log_matches_a_per_env_record():
    # A small ring (it must grow), ends at random, dropped episodes, several ends before a pop: each popped
    # episode carries the probabilities staged for its steps, as a plain per-env record of them says.
    rng = np.random.default_rng(0)
    n_envs = 3
    log = BehaviourLog(n_envs, capacity=4)
    running: list[list[tuple[int, float]]] = [[] for _ in range(n_envs)]
    pending: list[tuple[int, list[tuple[int, float]]]] = []
    popped = 0
    for step in range(400):
        states = rng.integers(0, 100, n_envs)
        probabilities = rng.uniform(0.1, 1.0, n_envs)
        log.stage(probabilities)
        log.append(states, np.zeros(n_envs, dtype=np.int32), np.zeros(n_envs, dtype=np.float32))
        for e in range(n_envs):
            running[e].append((int(states[e]), float(probabilities[e])))
        ending = np.flatnonzero(rng.random(n_envs) < (0.02 if step < 100 else 0.3))
        if ending.size and rng.random() < 0.2:
            log.drop(ending[:1])
            running[int(ending[0])] = []
            ending = ending[1:]
        if ending.size:
            log.end(ending, np.zeros(ending.size, dtype=bool))
            for e in ending.tolist():
                pending.append((e, running[e]))
                running[e] = []
        if pending and rng.random() < 0.3:
            batch, _ = log.pop_pending()
            assert [e for e, _ in pending] == batch.envs.tolist()
            for j, (_, steps) in enumerate(pending):
                length = len(steps)
                assert batch.states[:length, j].tolist() == [s for s, _ in steps]
                assert batch.behaviour[:length, j].tolist() == [p for _, p in steps]
                assert np.all(batch.behaviour[length:, j] == 1.0)
            popped += len(pending)
            pending = []
    assert popped > 50 and log._b_capacity > 4


def test_behaviour_probabilities_are_those_actions_were_taken_with():
    # Two envs, one update per finished episode: the greedy policy changes while the other env's episode runs,
    # and each step's probability must be the one of its own acting time (1 - eps + eps/4 when greedy then).
    eps = 0.4
    model = make_model(GridWorldVecEnv(2, seed=0, exploring_starts=True), epsilon=eps, episodes_per_update=1, seed=0)
    acted: dict[tuple[int, int], tuple[int, float]] = {}
    select, learn = model._select_actions, model._train
    changes_mid_episode = [0]

    def select_actions(states, at_start):
        greedy_now = model.greedy_policy[states].copy()
        actions = select(states, at_start)
        staged = model._log._staged
        for e in range(states.size):
            acted[(model._log.t, e)] = (int(actions[e] == greedy_now[e]) if not at_start[e] else -1, float(staged[e]))
        return actions

    def train(batch: BehaviourBatch) -> None:
        for j, env in enumerate(batch.envs.tolist()):
            start = model._log.t - int(batch.lengths[j])  # every episode of the batch ended this step
            for k in range(int(batch.lengths[j])):
                greedy, probability = acted[(start + k, env)]
                assert batch.behaviour[k, j] == probability
                if greedy >= 0:
                    assert probability == ((1 - eps + eps / 4) if greedy else eps / 4)
        before = model.greedy_policy.copy()
        learn(batch)
        changes_mid_episode[0] += int((model.greedy_policy != before).any())

    model._select_actions, model._train = select_actions, train
    model.learn(3_000)
    assert changes_mid_episode[0] > 10


def test_exploring_starts_first_action_is_uniform_with_probability_one_over_n():
    model = make_model(GridWorldVecEnv(4), exploring_starts=True, epsilon=0.1, seed=0)
    model._log = BehaviourLog(4000)
    model.greedy_policy[:] = DOWN
    first = model._select_actions(np.full(4000, 8), np.ones(4000, dtype=bool))
    assert np.all(np.abs(np.bincount(first, minlength=4) - 1000) < 120)
    assert np.all(model._log._staged == 0.25)
    later = model._select_actions(np.full(4000, 8), np.zeros(4000, dtype=bool))
    assert np.mean(later == DOWN) == pytest.approx(0.925, abs=0.02)
    np.testing.assert_array_equal(model._log._staged, np.where(later == DOWN, 0.925, 0.025))


def test_table_behaviour_samples_its_probabilities():
    table = np.tile([0.1, 0.2, 0.3, 0.4], (12, 1))
    model = make_model(GridWorldVecEnv(4), behaviour=table, seed=0)
    model._log = BehaviourLog(20_000)
    actions = model._select_actions(np.full(20_000, 8), np.zeros(20_000, dtype=bool))
    np.testing.assert_allclose(np.bincount(actions, minlength=4) / 20_000, table[8], atol=0.015)
    np.testing.assert_array_equal(model._log._staged, table[8, actions])


# --------------------------------------------------------------------------------- convergence
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_4x3_reaches_the_optimal_policy(seed):
    optimal = dp.value_iteration(GridWorldEnv(), gamma=1.0).policy
    assert optimal[FREE_4X3].tolist() == [1, 1, 1, 0, 0, 0, 3, 3, 3]
    model = make_model(GridWorldVecEnv(64, seed=seed, exploring_starts=True), gamma=1.0, seed=seed)
    watch = OptimalWatch(optimal)
    model.learn(2_000_000, callback=watch)
    assert watch.reached_at is not None, model.greedy_policy[FREE_4X3]


def test_blackjack_uniform_behaviour_is_within_0_01_of_the_optimum():
    model = make_model(BlackjackVecEnv(512, seed=0), behaviour="uniform", gamma=1.0, seed=0)
    model.learn(400_000)  # measured: gaps 0.002-0.004 on seeds 0-5 (0.001-0.003 after 1M steps, on 10 seeds)
    optimum = bm.policy_start_value(bm.FIGURE_5_2_POLICY, bm.Rules(sab=True))
    learned = bm.policy_start_value(model.greedy_policy, bm.Rules(sab=True))
    assert learned > optimum - 0.01


# ----------------------------------------------------------------------------- epsilon set later


def test_epsilon_set_between_learn_calls_takes_effect():
    model = make_model(GridWorldVecEnv(8, seed=0), seed=0)
    assert model.exploration_rate == 0.1 and model.policy.epsilon == 0.1
    model.epsilon = 0.5
    model.learn(100)
    assert model.exploration_rate == 0.5 and model.policy.epsilon == 0.5
    uniform = make_model(GridWorldVecEnv(8, seed=0), behaviour="uniform", seed=0)
    assert uniform.exploration_rate is None and uniform.policy.epsilon == 0.0  # predict is greedy then


# -------------------------------------------------------------------------------------- SB3 side
def test_tables_are_torch_buffers_of_the_policy():
    model = make_model(GridWorldVecEnv(4, exploring_starts=True), seed=0)
    model.learn(2_000)
    assert isinstance(model.policy, TabularPolicy)
    params = model.get_parameters()["policy"]
    assert set(params) >= {"q_table", "weight_table", "visit_counts", "greedy_actions"}
    assert np.array_equal(params["weight_table"].numpy(), model.cumulative_weights)
    assert isinstance(model.policy.q_tensor, th.Tensor) and model.cumulative_weights.sum() > 0
    np.testing.assert_array_equal(model.visited, model.visit_counts.sum(axis=1) > 0)


def test_predict_shapes_and_greedy_answers():
    model = make_model(GridWorldVecEnv(4, exploring_starts=True), seed=0)
    model.learn(20_000)
    assert model.visited[FREE_4X3].all()
    action, state = model.predict(8, deterministic=True)
    assert action.shape == () and state is None and action == model.greedy_policy[8]
    actions, _ = model.predict(np.array(FREE_4X3), deterministic=True)
    assert actions.shape == (9,)
    np.testing.assert_array_equal(actions, model.greedy_policy[FREE_4X3])
    explored, _ = model.predict(np.full(4_000, 8), deterministic=False)  # the epsilon-greedy behaviour
    assert np.mean(explored != model.greedy_policy[8]) == pytest.approx(0.075, abs=0.02)


def test_learn_counts_steps_and_calls_callbacks():
    model = make_model(GridWorldVecEnv(8, exploring_starts=True), seed=0)
    callback = CountSteps()
    assert model.learn(100, callback=callback) is model
    assert model.num_timesteps == 104 and callback.calls == 13 and callback.started == callback.ended == 1
    stopper = CountSteps(stop_at=5)
    model.learn(10_000, callback=stopper)
    assert stopper.calls == 5 and model.num_timesteps == 40


def test_logger_records_the_weights_and_the_share_of_steps_used():
    logger = KeepingLogger()
    model = make_model(GridWorldVecEnv(4, exploring_starts=True), seed=0)
    model.set_logger(logger)
    model.learn(5_000, log_interval=1)
    assert logger.dumps > 10
    values = logger.name_to_value
    assert values["train/mean_weight"] >= 1.0
    assert 0.0 < values["train/used_step_share"] <= 1.0
    assert values["train/exploration_rate"] == 0.1 and "train/states_visited" in values
    plain = make_model(GridWorldVecEnv(4, exploring_starts=True), behaviour="uniform", seed=0)
    plain.set_logger(Logger(folder=None, output_formats=[]))
    plain.learn(3_000)
    assert plain.logger.name_to_value["time/total_timesteps"] == plain.num_timesteps
    assert "train/exploration_rate" not in plain.logger.name_to_value


def test_dummy_vec_env_and_env_ids():
    env = make_vec_env("GridWorld4x3-v0", n_envs=4, seed=0)
    assert isinstance(env, DummyVecEnv)
    model = make_model(env, seed=0)
    model.learn(2_000)
    assert model.num_timesteps == 2_000 and model.visit_counts.sum() > 0
    blackjack = make_model("Blackjack-v1", behaviour="uniform", seed=0)  # Tuple observations, 1 env
    blackjack.learn(500)
    assert blackjack.visit_counts.sum() > 0


def test_truncated_episodes_can_be_left_out():
    # A time limit of 3 steps cuts most episodes of the 4x3 world from the start.
    env = GridWorldVecEnv(8, seed=0, max_episode_steps=3)
    kept = make_model(env, seed=0).learn(2_000)
    left_out = make_model(GridWorldVecEnv(8, seed=0, max_episode_steps=3), learn_from_truncated=False, seed=0)
    left_out.learn(2_000)
    assert left_out.visit_counts.sum() < kept.visit_counts.sum()
    assert left_out.visit_counts[8].sum() == 0  # from the start (8) the goal is 5+ steps away: always truncated


def test_first_visit_learns_each_pair_once_per_episode():
    batch = BehaviourBatch(
        states=np.array([[8], [8], [9]]),
        actions=np.array([[UP], [UP], [RIGHT]]),
        rewards=np.array([[-0.04], [-0.04], [1.0]]),
        valid=np.ones((3, 1), dtype=bool),
        lengths=np.array([3]),
        envs=np.array([0]),
        behaviour=np.full((3, 1), 0.25),
    )
    every = make_model(GridWorldVecEnv(1), behaviour="uniform", recency=0, seed=0)
    first = make_model(GridWorldVecEnv(1), behaviour="uniform", first_visit=True, recency=0, seed=0)
    for model in (every, first):
        model.greedy_policy[[8, 9]] = [UP, RIGHT]
        model._train(batch)
    assert every.visit_counts[8, UP] == 2 and first.visit_counts[8, UP] == 1
    assert first.cumulative_weights[8, UP] == 16.0 and first.q_table[8, UP] == pytest.approx(0.92)


# --------------------------------------------------------- seeding, fixed starts, long episodes


def test_same_seed_same_tables_other_seed_different():
    def run(seed: int) -> np.ndarray:
        return make_model(GridWorldVecEnv(8, seed=seed, exploring_starts=True), seed=seed).learn(4_000).q_table.copy()

    a, b, c = run(3), run(3), run(4)
    assert np.array_equal(a, b) and not np.array_equal(a, c)

    def unseeded() -> np.ndarray:
        set_random_seed(5)
        return make_model(GridWorldVecEnv(8, seed=0), behaviour="uniform").learn(2_000).q_table.copy()

    assert np.array_equal(unseeded(), unseeded())


def test_an_env_that_always_starts_in_the_same_state_warns_only_with_exploring_starts():
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)
        make_model(gym.make("GridWorld4x3-v0"), seed=0).learn(500)  # soft behaviour: fixed starts are fine
    with pytest.warns(UserWarning, match="same state"):
        make_model(gym.make("GridWorld4x3-v0"), exploring_starts=True, seed=0).learn(5_000)


def test_episodes_of_an_env_without_a_time_limit_are_cut_and_learnt_from():
    model = make_model(GridWorldEnv(), max_episode_steps=12, epsilon=0.5, seed=0)  # no TimeLimit wrapper
    with pytest.warns(UserWarning, match="has run 12 steps without ending"):
        model.learn(3_000)
    assert model.visit_counts.sum() > 0 and model._log.longest() <= 12


def test_an_overflowing_weight_is_refused_before_the_tables_change():
    length = 1_100  # 2**1100 overflows
    batch = BehaviourBatch(
        states=np.full((length, 1), 8),
        actions=np.full((length, 1), UP),
        rewards=np.full((length, 1), -0.04),
        valid=np.ones((length, 1), dtype=bool),
        lengths=np.array([length]),
        envs=np.array([0]),
        behaviour=np.full((length, 1), 0.5),
    )
    model = make_model(GridWorldVecEnv(1), behaviour=np.full((12, 4), 0.25), seed=0)
    model.greedy_policy[8] = UP
    with pytest.raises(ValueError, match="importance weight overflowed"):
        model._train(batch)
    assert model.visit_counts.sum() == 0 and model.cumulative_weights.sum() == 0
