"""Bad hyperparameters and unsupported envs or spaces given to `sb3_mc.MonteCarloControl`, refused with a ValueError
naming them before any env is built, and the edges that are still good."""

from __future__ import annotations

import gymnasium as gym
import pytest
from gymnasium import spaces
from mc_control_helpers import make_model

from envs import GridWorldEnv, GridWorldVecEnv


class SpaceEnv(gym.Env):
    """An env that only has spaces: one-step episodes with random observations."""

    def __init__(self, observation_space: spaces.Space, action_space: spaces.Space | None = None) -> None:
        self.observation_space = observation_space
        self.action_space = action_space or spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return self.observation_space.sample(), {}

    def step(self, action):
        return self.observation_space.sample(), 0.0, True, False, {}


class CountingEnv(GridWorldEnv):
    """The 4x3 world, counting how many times it was constructed."""

    built = 0

    def __init__(self, **kwargs) -> None:
        type(self).built += 1
        super().__init__(**kwargs)


if "SB3MCTestCounting-v0" not in gym.registry:
    gym.register(id="SB3MCTestCounting-v0", entry_point=CountingEnv, max_episode_steps=100)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"gamma": 0.0},
        {"gamma": 1.5},
        {"alpha": 0.0},
        {"alpha": 1.5},
        {"epsilon": -0.1},
        {"epsilon": 1.1},
        {"epsilon": lambda progress: 2.0},
        {"recency": -1},
        {"recency": 1.5},
        {"switch_margin": -1},
        {"max_episode_steps": 0},
        {"episodes_per_update": 0},
        {"first_visit": "yes"},
        {"exploring_starts": "yes"},
    ],
    ids=lambda kw: "-".join(f"{k}={getattr(v, '__name__', v)}" for k, v in kw.items()),
)
def test_bad_hyperparameters_raise_before_building(kwargs):
    before = CountingEnv.built
    with pytest.raises(ValueError, match=next(iter(kwargs))):
        make_model("SB3MCTestCounting-v0", **kwargs)
    assert CountingEnv.built == before, "the env was built before the hyperparameters were checked"


def test_good_hyperparameter_edges_are_accepted():
    model = make_model(GridWorldVecEnv(2), gamma=1.0, alpha=1.0, epsilon=1.0, recency=0, switch_margin=0.0)
    assert model.alpha == 1.0 and model.epsilon == 1.0 and model.recency == 0
    model = make_model(GridWorldVecEnv(2), epsilon=0.0, max_episode_steps=None, episodes_per_update=1)
    assert model.max_episode_steps is None


@pytest.mark.parametrize("exploring_starts", [True, False])
@pytest.mark.parametrize("env_id, name", [("CartPole-v1", "Box"), ("Pendulum-v1", "Box")])
def test_unsupported_env_ids_raise_value_error(env_id, name, exploring_starts):
    with pytest.raises(ValueError, match=name):
        make_model(env_id, exploring_starts=exploring_starts)


@pytest.mark.parametrize(
    "observation_space, action_space, name",
    [
        (spaces.Dict({"a": spaces.Discrete(3)}), None, "Dict"),
        (spaces.Tuple((spaces.Discrete(3), spaces.Box(0.0, 1.0, shape=(1,)))), None, "Box"),
        (spaces.MultiDiscrete([[2, 3], [4, 5]]), None, "MultiDiscrete"),
        (spaces.Discrete(3), spaces.Box(-1.0, 1.0, shape=(1,)), "Box"),
        (spaces.Discrete(3), spaces.MultiDiscrete([2, 2]), "MultiDiscrete"),
    ],
)
def test_unsupported_spaces_raise_value_error(observation_space, action_space, name):
    with pytest.raises(ValueError, match=name):
        make_model(SpaceEnv(observation_space, action_space), exploring_starts=False)
