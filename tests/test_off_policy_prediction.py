"""Tests of off-policy `MonteCarloPrediction` and of the importance-sampling array functions (Sutton & Barto 5.5-5.9).

The array functions are checked against plain per-episode Python written from the book's formulas; the
algorithm against those same formulas on the very episodes it learnt from (recorded by a VecEnv wrapper),
for every estimator, first- and every-visit; then coverage, bad probabilities, behaviour sources (uniform,
arrays, callables, MonteCarloControl, PPO; DQN refused), what `values`/`visited` report, and save/load.
"""

from __future__ import annotations

import math
import sys
from collections import defaultdict
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from prediction_helpers import soft
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnvWrapper

import envs
from sb3_mc import MonteCarloControl, MonteCarloPrediction
from sb3_mc import blackjack_model as bm
from sb3_mc.common.importance_sampling import (
    ESTIMATORS,
    backward_products,
    discounting_aware_returns,
    importance_ratios,
    importance_samples,
    ordinary_estimates,
    per_decision_returns,
    weighted_average,
    weighted_estimates,
)
from sb3_mc.common.returns import discounted_returns
from sb3_mc.common.tabular_spaces import StateIndexer
from sb3_mc.dp import policy_evaluation

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # examples.sutton_barto holds Example 5.5's env
    sys.path.insert(0, str(ROOT))

FREE_STATES = [0, 1, 2, 4, 6, 8, 9, 10, 11]
START = 8
RANDOM_POLICY_START_VALUE = -1.547  # the 4x3 world's uniform random policy from the start cell, gamma 1


class EpisodeRecorder(VecEnvWrapper):
    """Records every step of a VecEnv (observation acted in, action, reward, done) to rebuild the episodes."""

    def __init__(self, venv: Any) -> None:
        super().__init__(venv)
        self.steps: list[tuple[Any, np.ndarray, np.ndarray, np.ndarray]] = []
        self._obs: Any = None

    @staticmethod
    def _copy(obs: Any) -> Any:
        return tuple(np.array(part) for part in obs) if isinstance(obs, tuple) else np.array(obs)

    def reset(self) -> Any:
        self._obs = self._copy(self.venv.reset())
        return self._obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.array(actions)
        self.venv.step_async(actions)

    def step_wait(self) -> Any:
        obs, rewards, dones, infos = self.venv.step_wait()
        self.steps.append((self._obs, self._actions, np.array(rewards, dtype=np.float64), np.array(dones)))
        self._obs = self._copy(obs)
        return obs, rewards, dones, infos

    def episodes(self) -> list[tuple[list[int], list[int], list[float]]]:
        """The finished episodes, (states, actions, rewards) each, per env in the order they were played."""
        indexer = StateIndexer(self.observation_space)
        running: dict[int, tuple[list, list, list]] = defaultdict(lambda: ([], [], []))
        finished = []
        for obs, actions, rewards, dones in self.steps:
            states = indexer.index_batch(obs)
            for i in range(self.num_envs):
                episode = running[i]
                episode[0].append(int(states[i]))
                episode[1].append(int(actions[i]))
                episode[2].append(float(rewards[i]))
                if dones[i]:
                    finished.append(running.pop(i))
        return finished


def reference_estimates(
    episodes: list, target: np.ndarray, behaviour: np.ndarray, gamma: float, estimator: str, first_visit: bool
) -> dict[int, float]:
    """V per state straight from the book's formulas, one visit at a time (NaN: no estimate)."""
    numerators: dict[int, float] = defaultdict(float)
    denominators: dict[int, float] = defaultdict(float)
    visits: dict[int, int] = defaultdict(int)
    for states, actions, rewards in episodes:
        end = len(states)
        rho = [target[s, a] / behaviour[s, a] for s, a in zip(states, actions, strict=True)]
        seen: set[int] = set()
        for t, s in enumerate(states):
            if first_visit and s in seen:
                continue
            seen.add(s)
            if estimator in ("ordinary", "weighted"):
                w = math.prod(rho[t:])
                wg = w * sum(gamma ** (j - t) * rewards[j] for j in range(t, end))
            elif estimator == "per_decision":  # (5.14): each reward weighted by the ratios up to it
                w = 1.0
                wg = sum(gamma ** (j - t) * math.prod(rho[t : j + 1]) * rewards[j] for j in range(t, end))
            else:  # (5.9)/(5.10): flat partial returns Gbar_{t:h}, weighted by rho_{t:h-1}
                flat = [sum(rewards[t:h]) for h in range(t + 1, end + 1)]
                w = (1 - gamma) * sum(gamma ** (h - t - 1) * math.prod(rho[t:h]) for h in range(t + 1, end))
                w += gamma ** (end - t - 1) * math.prod(rho[t:end])
                wg = (1 - gamma) * sum(
                    gamma ** (h - t - 1) * math.prod(rho[t:h]) * flat[h - t - 1] for h in range(t + 1, end)
                )
                wg += gamma ** (end - t - 1) * math.prod(rho[t:end]) * flat[-1]
            visits[s] += 1
            numerators[s] += wg
            denominators[s] += w
    if estimator in ("weighted", "discounting_aware"):
        return {s: numerators[s] / denominators[s] if denominators[s] > 0 else math.nan for s in visits}
    return {s: numerators[s] / visits[s] for s in visits}


def padded(episodes: list[list[float]]) -> tuple[np.ndarray, np.ndarray]:
    """(time, episode) array of per-step values padded with 0, and the valid mask."""
    longest = max(len(e) for e in episodes)
    values = np.zeros((longest, len(episodes)))
    valid = np.zeros((longest, len(episodes)), dtype=bool)
    for k, episode in enumerate(episodes):
        values[: len(episode), k] = episode
        valid[: len(episode), k] = True
    return values, valid


# ------------------------------------------------------------------------------------------ the array functions
@pytest.fixture(scope="module")
def random_batch() -> tuple[list, list, np.ndarray, np.ndarray, np.ndarray]:
    """Episodes of lengths 1-12 with random rewards and ratios, some ratios 0, as lists and as padded arrays."""
    rng = np.random.default_rng(5)
    lengths = rng.integers(1, 13, size=40)
    rewards = [rng.normal(size=n).tolist() for n in lengths]
    ratios = [np.where(rng.random(n) < 0.1, 0.0, rng.uniform(0.2, 3.0, n)).tolist() for n in lengths]
    r, valid = padded(rewards)
    rho, _ = padded(ratios)
    return rewards, ratios, r, np.where(valid, rho, 1.0), valid


@pytest.mark.parametrize("gamma", [1.0, 0.9, 0.5])
@pytest.mark.parametrize("action_values", [False, True])
def test_array_functions_follow_the_books_formulas(random_batch, gamma, action_values):
    rewards, ratios, r, rho, valid = random_batch
    skip = 1 if action_values else 0  # for Q(S_t, A_t) the ratio of A_t itself is left out
    products = backward_products(rho, action_values)
    decisions = per_decision_returns(r, rho, gamma, action_values)
    numerators, weights = discounting_aware_returns(r, rho, gamma, action_values)
    for k, (rew, rat) in enumerate(zip(rewards, ratios, strict=True)):
        end = len(rew)
        for t in range(end):
            w = math.prod(rat[t + skip :])
            assert products[t, k] == pytest.approx(w, rel=1e-12, abs=1e-300)
            pd = sum(gamma ** (j - t) * math.prod(rat[t + skip : j + 1]) * rew[j] for j in range(t, end))
            assert decisions[t, k] == pytest.approx(pd, rel=1e-9, abs=1e-12)
            ratio = {h: math.prod(rat[t + skip : h]) for h in range(t + 1, end + 1)}  # rho_{t:h-1}
            d = (1 - gamma) * sum(gamma ** (h - t - 1) * ratio[h] for h in range(t + 1, end))
            d += gamma ** (end - t - 1) * ratio[end]
            n = (1 - gamma) * sum(gamma ** (h - t - 1) * ratio[h] * sum(rew[t:h]) for h in range(t + 1, end))
            n += gamma ** (end - t - 1) * ratio[end] * sum(rew[t:end])
            assert weights[t, k] == pytest.approx(d, rel=1e-9, abs=1e-12)
            assert numerators[t, k] == pytest.approx(n, rel=1e-9, abs=1e-12)
    # past each episode's end: weight 1 (up to rounding, 1 - gamma + gamma * 1), nothing to return
    assert np.all(products[~valid] == 1.0) and np.allclose(weights[~valid], 1.0, rtol=0, atol=1e-12)
    assert np.all(decisions[~valid] == 0.0) and np.all(numerators[~valid] == 0.0)


def test_at_gamma_1_discounting_aware_is_plain_importance_sampling(random_batch):
    _, _, r, rho, valid = random_batch
    numerators, weights = discounting_aware_returns(r, rho, 1.0)
    products = backward_products(rho)
    np.testing.assert_allclose(weights[valid], products[valid], rtol=1e-12)
    np.testing.assert_allclose(numerators[valid], (products * discounted_returns(r, 1.0))[valid], rtol=1e-9, atol=1e-12)


def test_a_zero_ratio_cuts_every_earlier_weight_of_its_episode():
    rho = np.array([[2.0], [0.0], [3.0], [1.0]])
    assert backward_products(rho)[:, 0].tolist() == [0.0, 0.0, 3.0, 1.0]
    assert backward_products(rho, action_values=True)[:, 0].tolist() == [0.0, 3.0, 1.0, 1.0]


def test_importance_ratios_of_taken_actions():
    ratios = importance_ratios(np.array([1.0, 0.0, 0.5]), np.array([0.25, 0.0, 0.5]), valid=np.array([1, 1, 0], bool))
    assert ratios.tolist() == [4.0, 0.0, 1.0]  # an action the target never takes: 0 whatever b; padding: 1


def test_weighted_average_is_the_incremental_update_one_return_at_a_time():
    rng = np.random.default_rng(1)
    keys = rng.integers(0, 6, size=200)
    weights = np.where(rng.random(200) < 0.3, 0.0, rng.uniform(0, 4, 200))
    returns = rng.normal(size=200)
    keys[keys == 5] = 4  # key 5: never seen; key 4 gets zero weights only below
    weights[keys == 4] = 0.0
    v, c, n = np.zeros(6), np.zeros(6), np.zeros(6, dtype=np.int64)
    for part in np.array_split(np.arange(200), 7):  # batches, as the algorithm gives them
        weighted_average(v, c, n, keys[part], weights[part], weights[part] * returns[part])
    v_ref, c_ref = np.zeros(6), np.zeros(6)
    for key, w, g in zip(keys, weights, returns, strict=True):  # Sutton & Barto 5.6, one return at a time
        c_ref[key] += w
        if c_ref[key] > 0:
            v_ref[key] += w / c_ref[key] * (g - v_ref[key])
    np.testing.assert_allclose(v, v_ref, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(c, c_ref)
    assert n.tolist() == np.bincount(keys, minlength=6).tolist()
    assert v[4] == 0.0 and c[4] == 0.0 and n[4] > 0  # visited, but no weight: no estimate yet


def test_running_estimates_of_one_state():
    w, g = np.array([0.0, 2.0, 0.0, 4.0]), np.array([1.0, 1.0, -1.0, -0.5])
    np.testing.assert_allclose(ordinary_estimates(w * g), [0.0, 1.0, 2 / 3, 0.0])
    estimates = weighted_estimates(w, w * g)
    assert np.isnan(estimates[0])
    np.testing.assert_allclose(estimates[1:], [1.0, 1.0, 0.0])
    assert weighted_estimates(w, w * g, empty=0.0)[0] == 0.0


def test_importance_samples_refuses_an_unknown_estimator(random_batch):
    with pytest.raises(ValueError, match="estimator must be one of"):
        importance_samples(random_batch[2], random_batch[3], 1.0, "bogus")


# ------------------------------------------------------------------------- the algorithm against the formulas
@pytest.mark.parametrize("estimator", ESTIMATORS)
@pytest.mark.parametrize("first_visit", [True, False])
def test_estimates_are_the_formulas_on_the_episodes_learnt_from(optimal_policy, estimator, first_visit):
    target, behaviour = soft(optimal_policy, 0.85), soft(optimal_policy, 0.4)  # a stochastic target
    env = EpisodeRecorder(envs.GridWorldVecEnv(4, seed=2, exploring_starts=True))
    model = MonteCarloPrediction(
        target,
        env,
        gamma=0.9,
        first_visit=first_visit,
        behaviour_policy=behaviour,
        importance_sampling=estimator,
        episodes_per_update=3,
        seed=2,
    )
    model.learn(1_500)
    expected = reference_estimates(env.episodes(), target, behaviour, 0.9, estimator, first_visit)
    values = model.values
    assert set(expected) == set(np.flatnonzero(model.visit_counts > 0).tolist())
    for state, value in expected.items():
        assert values[state] == pytest.approx(value, rel=1e-9, abs=1e-12, nan_ok=True), state


def test_off_policy_estimates_converge_to_the_targets_values(optimal_policy):
    exact = policy_evaluation(envs.GridWorldEnv(), optimal_policy, gamma=1.0)
    for estimator in ("weighted", "ordinary"):
        model = MonteCarloPrediction(
            optimal_policy,
            envs.GridWorldVecEnv(512, seed=0, exploring_starts=True),
            behaviour_policy=soft(optimal_policy, 0.7),
            importance_sampling=estimator,
            seed=0,
        )
        model.learn(1_000_000)
        error = np.max(np.abs(model.values[FREE_STATES] - exact[FREE_STATES]))
        assert error < {"weighted": 0.04, "ordinary": 0.08}[estimator], (estimator, error)


def test_discounting_aware_equals_plain_importance_sampling_at_gamma_1(optimal_policy):
    def values(estimator: str) -> np.ndarray:
        env = envs.GridWorldVecEnv(8, seed=4, exploring_starts=True)
        model = MonteCarloPrediction(optimal_policy, env, behaviour_policy="uniform", importance_sampling=estimator)
        model.set_random_seed(4)
        return model.learn(4_000).values

    np.testing.assert_allclose(values("discounting_aware"), values("weighted"), rtol=1e-12, equal_nan=True)
    np.testing.assert_allclose(values("discounting_aware_ordinary"), values("ordinary"), rtol=1e-12, equal_nan=True)


def test_on_policy_with_a_probability_array_target_samples_it():
    model = MonteCarloPrediction(np.full((12, 4), 0.25), envs.GridWorldVecEnv(64, seed=0), seed=0)
    model.learn(300_000)
    assert model.values[START] == pytest.approx(RANDOM_POLICY_START_VALUE, abs=0.1)
    assert model.predict(START)[0] in range(4)
    lean = MonteCarloPrediction(soft(np.zeros(12, dtype=np.int64), 0.97), envs.GridWorldVecEnv(2, seed=0), seed=0)
    assert lean.predict(np.array([START, 0]), deterministic=True)[0].tolist() == [0, 0]  # the most likely action


def test_off_policy_predict_gives_the_target_actions(optimal_policy):
    model = MonteCarloPrediction(optimal_policy, envs.GridWorldVecEnv(4, seed=0), behaviour_policy="uniform")
    assert model.predict(np.arange(12))[0].tolist() == optimal_policy.tolist()


# -------------------------------------------------------------------------------- what the tables report
def one_state_env():
    from examples.sutton_barto.one_state_env import OneStateEnv

    return OneStateEnv()


def test_a_state_reached_only_by_zero_ratio_episodes_has_no_weighted_estimate():
    # Behaviour: right (never the target's action) with probability 0.98; every episode so far ended that way.
    models = {}
    for estimator in ("weighted", "ordinary"):
        model = MonteCarloPrediction(
            np.array([0]), one_state_env(), behaviour_policy=np.array([[0.02, 0.98]]), importance_sampling=estimator
        )
        model.set_random_seed(0)
        models[estimator] = model.learn(30)
    weighted, ordinary = models["weighted"], models["ordinary"]
    assert weighted.visit_counts[0] == ordinary.visit_counts[0] > 20
    assert weighted.return_weights[0] == 0.0
    assert np.isnan(weighted.values[0]) and not weighted.visited[0]  # sum W = 0: no estimate, however many visits
    assert ordinary.values[0] == 0.0 and ordinary.visited[0]  # the mean of the W G seen so far, all 0


def test_weighted_importance_sampling_is_exactly_1_on_example_5_5():
    model = MonteCarloPrediction(np.array([0]), DummyVecEnv([one_state_env] * 4), behaviour_policy="uniform")
    model.set_random_seed(0)
    model.learn(6_000)
    assert model.values[0] == 1.0 and model.return_weights[0] > 0


# ------------------------------------------------------------------------------------------------ coverage
def test_an_array_behaviour_that_does_not_cover_the_target_is_refused_at_construction(optimal_policy):
    behaviour = soft(optimal_policy, 0.4)
    behaviour[[1, 4, 6, 9], optimal_policy[[1, 4, 6, 9]]] = 0.0
    behaviour[[1, 4, 6, 9]] /= behaviour[[1, 4, 6, 9]].sum(axis=1, keepdims=True)
    with pytest.raises(ValueError, match=r"probability 0 to actions the target policy takes, in 4 state\(s\)") as info:
        MonteCarloPrediction(optimal_policy, envs.GridWorldVecEnv(2), behaviour_policy=behaviour)
    message = str(info.value)
    assert f"action {optimal_policy[1]} in state 1 (index 1)" in message and "coverage" in message
    # a stochastic target: every action it may take must be covered
    target = soft(optimal_policy, 0.9)
    with pytest.raises(ValueError, match="coverage"):
        MonteCarloPrediction(target, envs.GridWorldVecEnv(2), behaviour_policy=soft(optimal_policy, 1.0))


def test_a_callable_behaviour_that_does_not_cover_the_target_is_refused_when_met():
    # Blackjack, target stick on 20+; the behaviour never sticks on 20 against a 10 (an action the target takes).
    def behaviour(obs):
        player_sum, dealer, _ace = obs
        return [0.0, 1.0] if (player_sum, dealer) == (20, 10) else [0.5, 0.5]

    model = MonteCarloPrediction(
        bm.threshold_policy(20), envs.BlackjackVecEnv(64, seed=0), behaviour_policy=behaviour, seed=0
    )
    with pytest.raises(ValueError, match=r"action 0 in state \(20, 10, [01]\)"):
        model.learn(20_000)


# ------------------------------------------------------------------------------------- bad probabilities
@pytest.mark.parametrize(
    "bad, problem",
    [
        (np.full((12, 3), 1 / 3), r"shape \(n_states, n_actions\) = \(12, 4\)"),
        (np.full((11, 4), 0.25), r"shape \(n_states, n_actions\)"),
        (np.full((12, 4, 1), 0.25), "shape"),
        (np.where(np.eye(12, 4) > 0, np.nan, 0.25), "non-finite probabilities in 0 \\(index 0\\)"),
        (np.tile([1.5, -0.5, 0.0, 0.0], (12, 1)), "negative probabilities"),
        (np.full((12, 4), 0.3), r"do not sum to 1 in 0 \(index 0\), 1 \(index 1\), 2 \(index 2\), ... \(12 states\)"),
        (np.full((12, 4), True), "must hold numbers"),
        ("greedy", "must be 'uniform'"),
        (42, "must be 'uniform', an array of probabilities"),
    ],
    ids=["actions", "states", "3d", "nan", "negative", "sum", "bool", "string", "int"],
)
def test_bad_behaviour_probabilities_are_refused_naming_the_problem(optimal_policy, bad, problem):
    with pytest.raises(ValueError, match=problem):
        MonteCarloPrediction(optimal_policy, envs.GridWorldVecEnv(2), behaviour_policy=bad)


def test_bad_target_probabilities_are_refused_on_and_off_policy():
    for kwargs in ({}, {"behaviour_policy": "uniform"}):
        with pytest.raises(ValueError, match="do not sum to 1"):
            MonteCarloPrediction(np.full((12, 4), 0.2), envs.GridWorldVecEnv(2), **kwargs)


def test_a_callable_behaviour_giving_bad_rows_is_refused_naming_the_state(optimal_policy):
    model = MonteCarloPrediction(optimal_policy, envs.GridWorldVecEnv(2, seed=0), behaviour_policy=lambda obs: [1, 1])
    with pytest.raises(ValueError, match=r"4 action probabilities per state, got shape \(2,\)"):
        model.learn(10)
    model = MonteCarloPrediction(optimal_policy, envs.GridWorldVecEnv(2, seed=0), behaviour_policy=lambda obs: [1] * 4)
    with pytest.raises(ValueError, match=r"do not sum to 1 in 8 \(index 8\)"):
        model.learn(10)


def test_a_callable_target_read_as_a_distribution_is_refused_off_policy():
    with pytest.raises(ValueError, match="a callable target returns actions"):  # deterministic=True takes it
        MonteCarloPrediction(lambda obs: 0, envs.GridWorldVecEnv(2), behaviour_policy="uniform", deterministic=False)


def test_estimator_and_step_size_checks(optimal_policy):
    env = envs.GridWorldVecEnv(2)
    with pytest.raises(ValueError, match="importance_sampling must be one of 'ordinary', 'weighted'"):
        MonteCarloPrediction(optimal_policy, env, behaviour_policy="uniform", importance_sampling="normal")
    with pytest.raises(ValueError, match="alpha=0.1 is a constant step size"):
        MonteCarloPrediction(optimal_policy, env, behaviour_policy="uniform", alpha=0.1)
    MonteCarloPrediction(optimal_policy, env, behaviour_policy="uniform", importance_sampling="ordinary", alpha=0.1)
    model = MonteCarloPrediction(optimal_policy, envs.GridWorldVecEnv(4, seed=0), behaviour_policy="uniform").learn(500)
    model.importance_sampling = "ordinary"  # a ratio of sums cannot go on as a mean
    with pytest.raises(ValueError, match="the value tables hold weighted"):
        model.learn(100)
    model.importance_sampling = "discounting_aware"  # another ratio of sums: fine
    model.learn(100)


# ---------------------------------------------------------------------------------------- behaviour sources
def test_a_callable_behaviour_is_asked_once_per_state_and_learn(optimal_policy):
    calls: list[Any] = []

    def uniform(obs):
        calls.append(obs)
        return np.full(4, 0.25)

    array_model = MonteCarloPrediction(optimal_policy, envs.GridWorldVecEnv(8, seed=0), behaviour_policy="uniform")
    model = MonteCarloPrediction(optimal_policy, envs.GridWorldVecEnv(8, seed=0), behaviour_policy=uniform)
    for m in (array_model, model):
        m.set_random_seed(0)
        m.learn(5_000)
    assert sorted(calls) == sorted(set(calls)) and set(calls) <= set(FREE_STATES)
    np.testing.assert_array_equal(model.values, array_model.values)  # the same draws give the same episodes
    model.learn(100)
    assert len(calls) > len(set(calls))  # asked again in the next learn: the policy may have changed


def test_monte_carlo_control_as_behaviour_and_as_target():
    env = envs.GridWorldVecEnv(16, seed=0, exploring_starts=True)
    control = MonteCarloControl("TabularPolicy", env, epsilon=0.2, seed=0).learn(50_000)
    greedy = control.greedy_policy.copy()
    model = MonteCarloPrediction(greedy, envs.GridWorldVecEnv(16, seed=1), behaviour_policy=control, seed=1)
    model.learn(2_000)
    expected = np.full((12, 4), 0.05)
    expected[np.arange(12), greedy] += 0.8
    np.testing.assert_allclose(model._behaviour.rows(np.arange(12)), expected)
    control.policy.epsilon = 0.6  # its behaviour now: read again at the next learn
    model.learn(100)
    assert model._behaviour.rows(np.array([0]))[0].max() == pytest.approx(0.4 + 0.15)
    # its greedy policy as a deterministic target, off-policy
    target = MonteCarloPrediction(control, envs.GridWorldVecEnv(4, seed=0), behaviour_policy="uniform", seed=0)
    target.learn(2_000)
    np.testing.assert_array_equal(target._ratios.table.argmax(axis=1), greedy)
    control.policy.epsilon = 0.0  # a greedy behaviour does not cover a uniform target
    with pytest.raises(ValueError, match="coverage"):
        MonteCarloPrediction(np.full((12, 4), 0.25), env, behaviour_policy=control).learn(10)


def test_sb3_models_as_behaviour(optimal_policy):
    from stable_baselines3 import DQN, PPO

    env = DummyVecEnv([lambda: gym.make("GridWorld4x3-v0")])  # a time limit: a near-uniform walk may go on
    ppo = PPO("MlpPolicy", env, n_steps=32, batch_size=32, seed=0)
    model = MonteCarloPrediction(optimal_policy, env, behaviour_policy=ppo, seed=0).learn(2_000)
    obs, _ = ppo.policy.obs_to_tensor(np.arange(12))
    probs = ppo.policy.get_distribution(obs).distribution.probs.detach().numpy()
    np.testing.assert_allclose(model._behaviour.rows(np.arange(12)), probs, rtol=1e-6)
    assert model.visit_counts.sum() > 0
    dqn = DQN("MlpPolicy", env, buffer_size=100, learning_starts=0, seed=0)
    with pytest.raises(ValueError, match="DQN, which acts epsilon-greedily .* no action distribution"):
        MonteCarloPrediction(optimal_policy, env, behaviour_policy=dqn)
    other_ppo = PPO("MlpPolicy", DummyVecEnv([lambda: envs.GridWorldEnv(rows=4, cols=4)]), n_steps=32, batch_size=32)
    with pytest.raises(ValueError, match="observation space Discrete"):
        MonteCarloPrediction(optimal_policy, env, behaviour_policy=other_ppo)
