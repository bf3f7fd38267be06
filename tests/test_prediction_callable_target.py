"""Off-policy `MonteCarloPrediction` takes a callable target that returns actions, as on-policy prediction does:
with `deterministic=True` (the default) it is the one-hot policy of its actions; with False it is refused."""

from __future__ import annotations

import numpy as np
import pytest

import envs
from sb3_mc import MonteCarloPrediction

STEPS = 3000


def learnt(target, deterministic: bool = True, **kwargs) -> MonteCarloPrediction:
    env = envs.GridWorldVecEnv(4, seed=3)
    model = MonteCarloPrediction(target, env, behaviour_policy="uniform", seed=3, deterministic=deterministic, **kwargs)
    return model.learn(STEPS)


def one_hot(actions: np.ndarray, n_actions: int = 4) -> np.ndarray:
    table = np.zeros((actions.size, n_actions))
    table[np.arange(actions.size), actions] = 1.0
    return table


@pytest.mark.parametrize("estimator", ["weighted", "ordinary", "per_decision"])
def test_a_callable_target_equals_its_one_hot_array_exactly(optimal_policy, estimator):
    asked: list[int] = []

    def target(observation):  # the 4x3 world's observation is its state index
        asked.append(int(observation))
        return int(optimal_policy[int(observation)])

    from_callable = learnt(target, importance_sampling=estimator)
    from_array = learnt(one_hot(optimal_policy), importance_sampling=estimator)
    from_actions = learnt(optimal_policy, importance_sampling=estimator)
    assert from_callable.visited.any()
    for other in (from_array, from_actions):
        np.testing.assert_array_equal(from_callable.values, other.values)  # NaN where unvisited, in both
        np.testing.assert_array_equal(from_callable.return_weights, other.return_weights)
        np.testing.assert_array_equal(from_callable.visit_counts, other.visit_counts)
    assert len(asked) == len(set(asked))  # asked once per state in one learn
    actions, _ = from_callable.predict(np.arange(12), deterministic=True)
    np.testing.assert_array_equal(actions, optimal_policy)


def test_a_callable_target_is_asked_again_in_each_learn(optimal_policy):
    asked: list[int] = []

    def target(observation):
        asked.append(int(observation))
        return int(optimal_policy[int(observation)])

    model = learnt(target)
    first = len(asked)
    assert 0 < first <= 12
    model.learn(STEPS)
    assert first < len(asked) <= 2 * first + 12


def test_a_stochastic_reading_of_a_callable_target_is_refused_in_one_line():
    with pytest.raises(ValueError, match=r"a callable target returns actions") as raised:
        MonteCarloPrediction(lambda obs: 0, envs.GridWorldVecEnv(2), behaviour_policy="uniform", deterministic=False)
    message = str(raised.value)
    assert "\n" not in message and "pass deterministic=True" in message


@pytest.mark.parametrize(
    ("answer", "shown"), [(4, "4"), (-1, "-1"), (None, "None"), (True, "True"), (0.5, "0.5"), ([0.25] * 4, r"\[")]
)
def test_a_callable_target_returning_no_action_is_refused_naming_the_observation(answer, shown):
    model = MonteCarloPrediction(lambda obs: answer, envs.GridWorldVecEnv(2, seed=0), behaviour_policy="uniform")
    with pytest.raises(
        ValueError, match=rf"^the target policy returned {shown}.* for the observation 8: it must return"
    ):
        model.learn(10)
