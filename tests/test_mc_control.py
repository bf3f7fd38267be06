"""`sb3_mc.MonteCarloControl` built and asked for actions: construction, state indexing, predict, exploring
starts and the epsilon schedule (worlds: see mc_control_helpers.py)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from mc_control_helpers import DOWN, LEFT, make_model
from stable_baselines3.common.callbacks import (
    BaseCallback,
)

from envs import GridWorldVecEnv
from sb3_mc import TabularPolicy


class OffsetWalkEnv(gym.Env):
    """Observations Discrete(5, start=-2), actions Discrete(3, start=1): action a moves by a - 2.

    Starts at -2; reaching 2 ends the episode with reward 1, every other step pays -0.1; episodes are cut after
    10 steps. Rejects actions outside its action space, so an algorithm that forgets the action offset fails here.
    """

    def __init__(self) -> None:
        self.observation_space = spaces.Discrete(5, start=-2)
        self.action_space = spaces.Discrete(3, start=1)
        self.pos = -2
        self.steps = 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.pos = -2
        self.steps = 0
        return self.pos, {}

    def step(self, action):
        if not self.action_space.contains(action):
            raise ValueError(f"action {action!r} outside {self.action_space}")
        self.pos = int(np.clip(self.pos + int(action) - 2, -2, 2))
        self.steps += 1
        done = self.pos == 2
        return self.pos, 1.0 if done else -0.1, done, self.steps >= 10 and not done, {}


class GridMultiDiscreteEnv(gym.Env):
    """A 2x3 grid observed as MultiDiscrete([2, 3]) (row, col); the goal is (1, 2). Actions: 0 down, 1 right.

    Episodes are cut after 10 steps.
    """

    def __init__(self) -> None:
        self.observation_space = spaces.MultiDiscrete([2, 3])
        self.action_space = spaces.Discrete(2)
        self.pos = np.zeros(2, dtype=np.int64)
        self.steps = 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.pos = np.zeros(2, dtype=np.int64)
        self.steps = 0
        return self.pos.copy(), {}

    def step(self, action):
        if int(action) == 0:
            self.pos[0] = min(self.pos[0] + 1, 1)
        else:
            self.pos[1] = min(self.pos[1] + 1, 2)
        self.steps += 1
        done = bool(self.pos[0] == 1 and self.pos[1] == 2)
        return self.pos.copy(), 1.0 if done else -0.1, done, self.steps >= 10 and not done, {}


def test_construct_with_env_id():
    model = make_model("GridWorld4x3-v0", exploring_starts=True)
    assert isinstance(model.policy, TabularPolicy)
    assert model.env.num_envs == 1
    assert model.env.get_attr("exploring_starts") == [False]  # random starts are on only inside learn
    assert model.q_table.shape == (12, 4) and model.q_table.dtype == np.float64
    assert model.visit_counts.shape == (12, 4) and model.visit_counts.dtype == np.int64
    assert model.greedy_policy.shape == (12,)
    assert not model.q_table.any() and not model.visit_counts.any()
    assert model.gamma == 1.0 and model.exploring_starts is True


def test_construct_with_env_none():
    # Either a model without env (to be given one by set_env) or a clear ValueError; not an AttributeError.
    try:
        model = make_model(None)
    except ValueError as error:
        assert "env" in str(error)
    else:
        assert model.env is None


def test_q_init():
    model = make_model("GridWorld4x3-v0", policy_kwargs={"q_init": 1.5})
    assert np.all(model.q_table == 1.5)
    with pytest.raises(ValueError, match="policy_kwargs"):
        make_model("GridWorld4x3-v0", policy_kwargs={"net_arch": [64]})


def test_discrete_offsets_for_observations_and_actions():
    model = make_model(OffsetWalkEnv(), exploring_starts=False, epsilon=0.2, seed=0)
    assert model.n_states == 5 and model.n_actions == 3
    model.learn(400)  # would raise inside the env if an action came without its +1 offset
    assert model.visit_counts.sum() > 0
    model.greedy_policy[:] = [0, 1, 2, 0, 1]
    action, state = model.predict(-2, deterministic=True)
    assert state is None and action.shape == () and int(action) == 1
    actions, _ = model.predict(np.array([-2, -1, 0, 1, 2]), deterministic=True)
    assert actions.shape == (5,)
    assert actions.tolist() == [1, 2, 3, 1, 2]
    assert all(model.action_space.contains(int(a)) for a in actions)
    with pytest.raises(ValueError, match="outside"):
        model.predict(3)
    with pytest.raises(ValueError, match="outside"):
        model.predict(np.array([0, -3]))
    # The walker learns to go right (action 3): from -2, returns of -0.1 * steps + 1.
    model.greedy_policy[:] = 0
    model.learn(3000)
    assert model.predict(np.array([-2, -1, 0, 1]), deterministic=True)[0].tolist() == [3, 3, 3, 3]


def test_multidiscrete_observations():
    model = make_model(GridMultiDiscreteEnv(), exploring_starts=True, seed=0)
    assert model.n_states == 6
    model.learn(200)
    action, _ = model.predict(np.array([0, 0]), deterministic=True)
    assert action.shape == ()
    actions, _ = model.predict(np.array([[0, 0], [1, 1], [0, 2]]), deterministic=True)
    assert actions.shape == (3,)
    # visited: (0, 0) = state 0 always; the goal (1, 2) = state 5 is never a decision state.
    assert model.visit_counts[0].sum() > 0 and model.visit_counts[5].sum() == 0
    with pytest.raises(ValueError):
        model.predict(np.array([2, 0]))


def test_blackjack_tuple_observations():
    model = make_model("Blackjack-v1", seed=0)
    assert model.n_states == 704 and model.q_table.shape == (704, 2)
    action, state = model.predict((14, 5, 0), deterministic=True)
    assert state is None and action.shape == ()
    batch = (np.array([14, 20, 12]), np.array([5, 10, 1]), np.array([0, 1, 0]))
    actions, state = model.predict(batch, deterministic=True)
    assert state is None and actions.shape == (3,)
    model.greedy_policy[:] = 0
    model.greedy_policy[14 * 22 + 5 * 2 + 0] = 1
    assert int(model.predict((14, 5, 0), deterministic=True)[0]) == 1
    assert model.predict(batch, deterministic=True)[0].tolist() == [1, 0, 0]
    with pytest.raises(ValueError, match="outside"):
        model.predict((40, 5, 0))
    # the observations of a VecEnv reset go through predict as they are
    obs = model.env.reset()
    assert model.predict(obs)[0].shape == (1,)


def test_predict_deterministic_is_greedy_and_epsilon_one_is_uniform():
    model = make_model(GridWorldVecEnv(4), epsilon=1.0, seed=0)
    rng = np.random.default_rng(0)
    model.greedy_policy[:] = rng.integers(0, 4, size=12)
    states = np.arange(12)
    actions, state = model.predict(states, deterministic=True)
    assert state is None
    np.testing.assert_array_equal(actions, model.greedy_policy)
    random_actions, _ = model.predict(np.full(4000, 8), deterministic=False)
    counts = np.bincount(random_actions, minlength=4)
    assert np.all(np.abs(counts - 1000) < 120), counts
    greedy_model = make_model(GridWorldVecEnv(4), epsilon=0.0)
    greedy_model.greedy_policy[8] = LEFT
    assert np.all(greedy_model.predict(np.full(100, 8), deterministic=False)[0] == LEFT)


def test_exploring_starts_first_action_is_uniform_then_greedy():
    model = make_model(GridWorldVecEnv(4), exploring_starts=True, epsilon=0.0, seed=0)
    model.greedy_policy[:] = DOWN
    first = model._select_actions(np.full(4000, 8), np.ones(4000, dtype=bool))
    assert np.all(np.abs(np.bincount(first, minlength=4) - 1000) < 120)
    later = model._select_actions(np.full(100, 8), np.zeros(100, dtype=bool))
    assert np.all(later == DOWN)


def test_epsilon_schedule_is_followed():
    model = make_model(GridWorldVecEnv(4, exploring_starts=True), epsilon=lambda progress: 0.5 * progress, seed=0)
    assert model.exploration_rate == 0.5
    seen = []

    class Record(BaseCallback):
        def _on_step(self) -> bool:
            seen.append(self.model.exploration_rate)
            return True

    model.learn(400, callback=Record())
    assert seen[0] == pytest.approx(0.5 * (1 - 4 / 400), abs=0.01)
    assert seen[-1] == pytest.approx(0.0, abs=0.01)
    assert all(a >= b for a, b in zip(seen, seen[1:], strict=False))
    assert model.policy.epsilon == model.exploration_rate
