"""Bad hyperparameters given to `sb3_mc.OffPolicyMonteCarloControl`, at construction or set later, refused naming
them before anything changes."""

from __future__ import annotations

import numpy as np
import pytest
from off_policy_control_helpers import make_model

from envs import GridWorldVecEnv
from sb3_mc.common.hyperparameters import HyperparameterError


def not_soft() -> np.ndarray:
    table = np.full((12, 4), 0.25)
    table[2], table[7] = [0.5, 0.5, 0.0, 0.0], [0.0, 1 / 3, 1 / 3, 1 / 3]
    return table


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"behaviour": "greedy"}, "behaviour must be 'epsilon_greedy', 'uniform'"),
        ({"behaviour": np.full((12, 3), 1 / 3)}, r"shape \(n_states, n_actions\) = \(12, 4\)"),
        ({"behaviour": np.full(4, 0.25)}, "an \\(n_states, n_actions\\) array"),
        ({"behaviour": not_soft()}, r"soft .*states 2, 7 give an action probability 0"),
        ({"behaviour": np.full((12, 4), 0.3)}, "rows must sum to 1.*states 0, 1"),
        ({"behaviour": np.full((12, 4), np.nan)}, "NaN or infinite"),
        ({"behaviour": [["a"] * 4] * 12}, "behaviour must be"),
        ({"epsilon": 0.0}, r"epsilon must be a number in \(0, 1\]"),
        ({"epsilon": 1.5}, "epsilon"),
        ({"epsilon": "0.1"}, "epsilon"),
        ({"epsilon": lambda progress: progress}, "epsilon schedule at progress_remaining=0"),
        ({"behaviour": "uniform", "epsilon": 0.1}, "epsilon is for behaviour='epsilon_greedy'"),
        ({"recency": -1}, "recency"),
        ({"exploring_starts": "yes"}, "exploring_starts"),
        ({"gamma": 0.0}, "gamma"),
        ({"first_visit": 1}, "first_visit"),
    ],
)
def test_bad_hyperparameters_are_refused_naming_them(kwargs, message):
    with pytest.raises(ValueError, match=message):
        make_model(GridWorldVecEnv(2), **kwargs)


def test_a_bad_value_set_later_is_refused_before_anything_changes():
    model = make_model(GridWorldVecEnv(2), seed=0)
    model.learn(200)
    before = (model.num_timesteps, model.q_table.copy())
    model.epsilon = 0.0
    with pytest.raises(HyperparameterError, match="epsilon"):
        model.learn(100)
    model.epsilon = None
    model.behaviour = np.zeros((12, 4))
    with pytest.raises(HyperparameterError, match="soft"):
        model.learn(100)
    assert model.num_timesteps == before[0] and np.array_equal(model.q_table, before[1])
