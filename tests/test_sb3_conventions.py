"""What SB3's own test suite expects of an algorithm, checked on MonteCarloControl (written here, after SB3's tests).

Each test names the behaviour an SB3 user relies on: loggers without output formats, hyperparameters changed
between `learn` calls or at `load`, `predict` refusing what is no observation, `load(..., force_reset=False)`,
seeding (the model's `set_random_seed` and SB3's global one), and `predict` handing the state back.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from keeping_logger import KeepingLogger
from mc_control_helpers import corridor_vec_env, off_greedy_share
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.utils import set_random_seed

from envs import GridWorldVecEnv
from sb3_mc import MonteCarloControl, MonteCarloPrediction, OffPolicyMonteCarloControl
from sb3_mc.common.hyperparameters import HyperparameterError


class SucceedingEnv(gym.Env):
    """One-step episodes that report `is_success` (True every other episode), as goal envs do."""

    observation_space = gym.spaces.Discrete(2)
    action_space = gym.spaces.Discrete(2)

    def __init__(self) -> None:
        self.episodes = 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return 0, {}

    def step(self, action):
        self.episodes += 1
        return 1, 1.0, True, False, {"is_success": self.episodes % 2 == 0}


class RolloutHooks(BaseCallback):
    """Records each rollout start and end with the number of table updates made so far."""

    def __init__(self) -> None:
        super().__init__()
        self.events: list[tuple[str, int]] = []

    def _on_rollout_start(self) -> None:
        self.events.append(("start", self.model._n_updates))

    def _on_rollout_end(self) -> None:
        self.events.append(("end", self.model._n_updates))

    def _on_step(self) -> bool:
        return True


# ------------------------------------------------------------------------------------------ callbacks
@pytest.mark.parametrize("algorithm", [MonteCarloControl, OffPolicyMonteCarloControl])
def test_rollout_hooks_bracket_every_update(algorithm):
    # SB3 calls on_rollout_end before each update and on_rollout_start after it; callbacks rely on both.
    model = algorithm("TabularPolicy", GridWorldVecEnv(4, seed=0), seed=0, epsilon=0.5, episodes_per_update=4)
    hooks = RolloutHooks()
    model.learn(5_000, callback=hooks)
    kinds, updates = [kind for kind, _ in hooks.events], [n for _, n in hooks.events]
    rollouts = len(kinds) // 2
    assert rollouts >= 20 and kinds == ["start", "end"] * rollouts
    assert updates[0::2] == list(range(rollouts))  # rollout k starts after k updates ...
    assert updates[1::2] == updates[0::2]  # ... and none is made inside it
    assert model._n_updates in (rollouts - 1, rollouts)  # learn's final flush, if anything was pending


# ------------------------------------------------------------------------------------------- logging
def test_a_logger_without_output_formats_still_records():
    logger = KeepingLogger()
    model = MonteCarloControl("TabularPolicy", GridWorldVecEnv(4, exploring_starts=True), seed=0)
    model.set_logger(logger)
    model.learn(5_000, log_interval=1)
    assert logger.dumps > 10
    assert 0 < logger.name_to_value["time/fps"]
    assert logger.name_to_value["time/episodes"] == model._episode_num
    assert "rollout/ep_rew_mean" in logger.name_to_value and "train/states_visited" in logger.name_to_value


def test_a_plain_logger_keeps_the_final_figures():
    model = MonteCarloControl("TabularPolicy", GridWorldVecEnv(4, exploring_starts=True), seed=0)
    model.set_logger(Logger(folder=None, output_formats=[]))
    model.learn(3_000)
    assert model.logger.name_to_value["time/total_timesteps"] == model.num_timesteps


def test_success_rate_is_recorded():
    logger = KeepingLogger()
    model = MonteCarloControl("TabularPolicy", SucceedingEnv(), exploring_starts=False, seed=0)
    model.set_logger(logger)
    model.learn(200, log_interval=1)
    assert logger.name_to_value["rollout/success_rate"] == pytest.approx(0.5)


# --------------------------------------------------------------------- hyperparameters changed later


def test_epsilon_set_between_learn_calls_takes_effect():
    model = MonteCarloControl("TabularPolicy", GridWorldVecEnv(8, seed=0), exploring_starts=False, seed=0)
    assert off_greedy_share(model) == 0.0
    model.epsilon = 0.4
    share = off_greedy_share(model)
    assert model.exploration_rate == 0.4 and model.policy.epsilon == 0.4
    assert share == pytest.approx(0.4 * 3 / 4, abs=0.03)  # a random action is the greedy one a quarter of the time


@pytest.mark.parametrize("algorithm", [MonteCarloControl, OffPolicyMonteCarloControl])
def test_epsilon_set_later_reaches_predict_at_once(algorithm):
    # As DQN's predict reads the model's exploration rate: no learn() in between is needed.
    model = algorithm("TabularPolicy", GridWorldVecEnv(2, seed=0), epsilon=0.5, seed=0)
    model.learn(2_000)
    states = np.full(4_000, 8)
    greedy = model.greedy_policy[8]
    assert np.mean(model.predict(states, deterministic=False)[0] != greedy) == pytest.approx(0.5 * 3 / 4, abs=0.03)
    model.epsilon = 1e-9 if algorithm is OffPolicyMonteCarloControl else 0.0  # off-policy needs epsilon > 0
    assert np.mean(model.predict(states, deterministic=False)[0] != greedy) == 0.0
    model.epsilon = 2.0
    with pytest.raises(HyperparameterError, match=r"epsilon must be a number in \(?\[?0, 1\]"):
        model.predict(states, deterministic=False)
    assert np.array_equal(model.predict(states, deterministic=True)[0], np.full(4_000, greedy))


def test_recency_set_later_takes_effect():
    model = MonteCarloControl("TabularPolicy", GridWorldVecEnv(2), seed=0)
    model.recency = 0
    model.learn(10)
    assert model._clock.recency == 0


def make_any(algorithm, **kwargs):
    if algorithm is MonteCarloPrediction:
        return MonteCarloPrediction(np.zeros(12, dtype=np.int64), GridWorldVecEnv(2), seed=0, **kwargs)
    return algorithm("TabularPolicy", GridWorldVecEnv(2, exploring_starts=True), seed=0, **kwargs)


@pytest.mark.parametrize("algorithm", [MonteCarloControl, OffPolicyMonteCarloControl, MonteCarloPrediction])
def test_recency_means_the_same_in_every_algorithm(algorithm):
    # One clock: a return weighs tau**recency, tau = t / (1 + t / recency_horizon), tau = t without a horizon;
    # "auto" is 2 log10(state-action pairs) within 3..10 (3 for 48 pairs) and 600 episodes a pair / recency.
    for recency, horizon, expected in ((2, 1000.0, (50 / 1.05) ** 2), (2, None, 2500.0), (0, 1000.0, 1.0)):
        model = make_any(algorithm, recency=recency, recency_horizon=horizon)
        model._episodes_seen = 50
        assert model._recency_weight([]) == pytest.approx(expected, rel=1e-12)
    model = make_any(algorithm, recency="auto", recency_horizon="auto")
    assert model.recency_in_use == 3 and model.recency_horizon_in_use == 600 * 48 / 3
    model.recency_horizon = 10.0  # set later: the next learn weighs with it
    model.learn(10)
    assert model._clock.horizon == 10.0


def test_recency_defaults():
    # The reasons are in sb3_mc.common.averaging's docstring.
    algorithms = (MonteCarloControl, OffPolicyMonteCarloControl, MonteCarloPrediction)
    control, off, prediction = (make_any(algorithm) for algorithm in algorithms)
    assert (control.recency, control.recency_horizon) == ("auto", "auto")
    assert (off.recency, off.recency_horizon) == (1, None)
    assert (prediction.recency, prediction.recency_horizon) == (0, None)


# -------------------------------------------------------------------------------------------- predict


def test_a_list_of_tuple_observations_is_a_batch_of_observations():
    # Blackjack's observations are tuples of 3: a list of three hands must not be read as one column per hand.
    model = MonteCarloControl("TabularPolicy", "Blackjack-v1", seed=0)
    model.learn(20_000)
    hands = [(20, 10, 0), (13, 2, 1), (16, 7, 0)]
    one_by_one = [int(model.predict(hand, deterministic=True)[0]) for hand in hands]
    assert model.predict(hands, deterministic=True)[0].tolist() == one_by_one
    columns = tuple(np.array(column) for column in zip(*hands, strict=True))  # how a VecEnv hands them over
    assert model.predict(columns, deterministic=True)[0].tolist() == one_by_one
    with pytest.raises(ValueError, match="do not all fit"):
        model.predict([(20, 10, 0), (13, 2)])


def test_predict_hands_the_state_back():
    model = MonteCarloControl("TabularPolicy", GridWorldVecEnv(2), seed=0)
    state = (np.zeros(3),)
    assert model.predict(8, state=state)[1] is state
    assert model.policy.predict(np.array([8, 9]), state=state)[1] is state
    assert model.predict(8)[1] is None


# ----------------------------------------------------------------------------------------- set_env


def test_set_env_without_reset_keeps_the_running_episodes():
    env = corridor_vec_env()
    model = MonteCarloControl("TabularPolicy", env, exploring_starts=False, first_visit=False, seed=0)
    model.greedy_policy[:] = 0
    model.learn(7)
    model.set_env(env, force_reset=False)
    model.learn(13, reset_num_timesteps=False)
    assert model.visit_counts[0, 0] == 20


# ------------------------------------------------------------------------------------------- seeding
def stochastic_actions(model: MonteCarloControl) -> list[int]:
    return [int(model.predict(8, deterministic=False)[0]) for _ in range(200)]


def test_set_random_seed_reseeds_the_policy_too():
    first = MonteCarloControl("TabularPolicy", GridWorldVecEnv(1), epsilon=0.5, seed=0)
    second = MonteCarloControl("TabularPolicy", GridWorldVecEnv(1), epsilon=0.5, seed=1)
    second.greedy_policy[:] = first.greedy_policy
    first.set_random_seed(7)
    second.set_random_seed(7)
    actions = stochastic_actions(first)
    assert actions == stochastic_actions(second)
    assert len(set(actions)) == 4


def test_sb3_global_seed_makes_an_unseeded_run_reproducible():
    def run() -> tuple[np.ndarray, np.ndarray]:
        set_random_seed(3)
        model = MonteCarloControl("TabularPolicy", GridWorldVecEnv(8, seed=0, exploring_starts=True), epsilon=0.1)
        model.learn(2_000)
        return model.q_table.copy(), model.greedy_policy.copy()

    first, again = run(), run()
    np.testing.assert_array_equal(first[0], again[0])
    np.testing.assert_array_equal(first[1], again[1])
