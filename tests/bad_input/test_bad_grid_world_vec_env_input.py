"""Bad input to `envs.GridWorldVecEnv` (start options, numbers of envs, layouts, actions), refused with a ValueError.

Beside test_bad_env_input.py because two of its test names are also those of BlackjackVecEnv tests there.
"""

from __future__ import annotations

import numpy as np
import pytest
from world_facts import BAD, EYE, GOOD, OBSTACLE, START

from envs import GridWorldVecEnv


@pytest.mark.parametrize("start", [OBSTACLE, GOOD, BAD, 12, -1, 2.5, "2", True])
def test_set_options_invalid_start(start):
    env = GridWorldVecEnv(2, seed=0, transition=EYE)
    env.set_options([{"start": 0}, {}])
    with pytest.raises(ValueError, match="start state"):  # refused at once, and the options given before stay
        env.set_options({"start": start})
    assert env.reset().tolist() == [0, START]


@pytest.mark.parametrize("n_envs", [0, -1, 1.5, "2", None])
def test_invalid_n_envs(n_envs):
    with pytest.raises(ValueError):
        GridWorldVecEnv(n_envs)


def test_broken_layout_raises():
    with pytest.raises(ValueError, match="obstacle"):
        GridWorldVecEnv(2, obstacles=[(7, 7)])


@pytest.mark.parametrize(
    "actions",
    [
        np.array([5, 0, 0]),
        np.array([0, -1, 0]),
        np.array([0, 1.5, 0]),
        np.array([0, 1]),
        np.array([0, 1, 2, 3]),
        np.zeros((3, 2), dtype=int),
    ],
    ids=["5", "-1", "1.5", "too-few", "too-many", "3x2"],
)
def test_invalid_actions(actions):
    env = GridWorldVecEnv(3, seed=0)
    env.reset()
    with pytest.raises(ValueError):
        env.step(actions)
