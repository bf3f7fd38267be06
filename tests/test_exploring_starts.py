"""Tests of `sb3_mc.ExploringStarts` (random start states, Sutton & Barto 5.3) and `make_with_exploring_starts`.

Layouts used below:

- FrozenLake-v1 (4x4): holes 5, 7, 11, 12, goal 15, so 11 possible start states.
- CliffWalking-v1 (4x12): start 36, cliff 37..46 (never entered: stepping there sends the agent back to 36),
  goal 47, so 37 possible start states.
- Taxi-v4: state = encode(taxi_row, taxi_col, passenger_location, destination); passenger location 4 means
  "in the taxi"; the passenger is delivered (terminal) when its location equals the destination.
- Blackjack-v1: observation (player sum, dealer's showing card, usable ace); Example 5.3 of the book starts
  at player sums 12-21, dealer cards 1-10 and both values of the ace flag (200 states).
"""

from __future__ import annotations

from collections import Counter

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.envs.toy_text.blackjack import sum_hand, usable_ace
from stable_baselines3.common.env_util import make_vec_env

import envs
from sb3_mc import ExploringStarts
from sb3_mc.common.exploring_starts import make_with_exploring_starts

FROZEN_HOLES = {5, 7, 11, 12}
FROZEN_GOAL = 15
FROZEN_STARTS = set(range(16)) - FROZEN_HOLES - {FROZEN_GOAL}
CLIFF = set(range(37, 47))
CLIFF_GOAL = 47
CLIFF_STARTS = set(range(48)) - CLIFF - {CLIFF_GOAL}


def sample_starts(env: gym.Env, n: int, seed: int = 0) -> list:
    env.reset(seed=seed)
    return [env.reset()[0] for _ in range(n)]


def test_frozen_lake_starts_cover_every_non_terminal_state_uniformly():
    env = ExploringStarts(gym.make("FrozenLake-v1"))
    assert set(env.start_states.tolist()) == FROZEN_STARTS
    n = 2200
    starts = sample_starts(env, n)
    counts = Counter(starts)
    assert set(counts) == FROZEN_STARTS  # never a hole or the goal, and every other state
    expected = n / len(FROZEN_STARTS)  # 200; the binomial standard deviation is about 13.5
    assert all(abs(c - expected) < 60 for c in counts.values()), counts


def test_frozen_lake_state_is_set_and_steps_follow_the_model():
    env = ExploringStarts(gym.make("FrozenLake-v1"))
    env.reset(seed=3)
    base = env.unwrapped
    for _ in range(50):
        obs, _ = env.reset()
        assert base.s == obs
        assert base.lastaction is None
        action = int(env.action_space.sample())
        nxt, reward, terminated, _, _ = env.step(action)
        outcomes = {(int(s2), float(r), bool(t)) for p, s2, r, t in base.P[obs][action] if p > 0}
        assert (nxt, float(reward), terminated) in outcomes


def test_cliff_walking_never_starts_on_the_cliff_or_goal():
    env = ExploringStarts(gym.make("CliffWalking-v1"))
    assert set(env.start_states.tolist()) == CLIFF_STARTS
    starts = set(sample_starts(env, 1500))
    assert not starts & CLIFF
    assert CLIFF_GOAL not in starts
    assert starts == CLIFF_STARTS


def test_taxi_starts_only_with_the_passenger_not_delivered():
    env = ExploringStarts(gym.make("Taxi-v4"))
    base = env.unwrapped
    assert len(env.start_states) == 25 * (5 * 4 - 4)  # taxi anywhere; passenger at a depot or aboard, not at dest
    starts = sample_starts(env, 2000)
    decoded = [tuple(base.decode(s)) for s in starts]
    assert all(passenger != destination for _, _, passenger, destination in decoded)
    assert any(passenger == 4 for _, _, passenger, _ in decoded)  # passenger already in the taxi
    assert len(set(starts)) > 300
    for s in set(starts):
        assert s in set(env.start_states.tolist())


def test_blackjack_starts_cover_example_5_3_and_match_the_hands():
    env = ExploringStarts(gym.make("Blackjack-v1"))
    env.reset(seed=0)
    base = env.unwrapped
    seen = Counter()
    for _ in range(4000):
        obs, _ = env.reset()
        player_sum, dealer_card, ace = obs
        assert obs == (sum_hand(base.player), base.dealer[0], usable_ace(base.player))
        assert obs == base._get_obs()
        assert len(base.dealer) == 2
        seen[obs] += 1
    assert {o[0] for o in seen} == set(range(12, 22))
    assert {o[1] for o in seen} == set(range(1, 11))
    assert {o[2] for o in seen} == {0, 1}
    assert len(seen) == 200  # every (sum, dealer card, ace) combination
    _, reward, terminated, _, _ = env.step(0)  # stick ends the hand
    assert terminated and reward in (-1.0, 0.0, 1.0)


@pytest.mark.parametrize("env_id", ["FrozenLake-v1", "Blackjack-v1", "Taxi-v4", "GridWorld4x3-v0"])
def test_starts_are_reproducible_with_reset_seed(env_id):
    first = sample_starts(ExploringStarts(gym.make(env_id)), 40, seed=123)
    second = sample_starts(ExploringStarts(gym.make(env_id)), 40, seed=123)
    other = sample_starts(ExploringStarts(gym.make(env_id)), 40, seed=124)
    assert first == second
    assert first != other


def test_unsupported_env_raises_listing_what_is_supported():
    with pytest.raises(ValueError) as info:
        ExploringStarts(gym.make("CartPole-v1"))
    message = str(info.value)
    for name in ("FrozenLake", "CliffWalking", "Taxi", "Blackjack"):
        assert name in message


@pytest.mark.parametrize("env_id, start", [("FrozenLake-v1", 6), ("CliffWalking-v1", 13), ("Taxi-v4", 21)])
def test_start_option_is_respected_on_toy_text(env_id, start):
    env = ExploringStarts(gym.make(env_id))
    env.reset(seed=0)
    for _ in range(3):
        obs, _ = env.reset(options={"start": start})
        assert obs == start
        assert env.unwrapped.s == start


@pytest.mark.parametrize("start", [5, 15, 16, -1, "3"])  # a hole, the goal, outside, outside, not an int
def test_invalid_start_option_raises(start):
    env = ExploringStarts(gym.make("FrozenLake-v1"))
    with pytest.raises(ValueError, match="start"):
        env.reset(options={"start": start})


def test_start_option_on_the_grid_world():
    env = ExploringStarts(gym.make("GridWorld4x3-v0"))
    env.reset(seed=0)
    for start in (0, 4, 11):
        obs, _ = env.reset(options={"start": start})
        assert obs == start == env.unwrapped.s


def test_grid_world_wrapped_starts_in_free_cells():
    env = ExploringStarts(gym.make("GridWorld4x3-v0"))
    assert set(env.start_states.tolist()) == {0, 1, 2, 4, 6, 8, 9, 10, 11}
    assert set(sample_starts(env, 500)) == {0, 1, 2, 4, 6, 8, 9, 10, 11}


def test_starts_are_random_after_vec_env_auto_reset():
    # DummyVecEnv resets finished envs without options: the wrapper must randomise every reset itself.
    venv = make_vec_env("FrozenLake-v1", n_envs=4, seed=0, wrapper_class=ExploringStarts)
    obs = venv.reset()
    starts = set(obs.tolist())
    rng = np.random.default_rng(0)
    for _ in range(400):
        obs, _, dones, _ = venv.step(rng.integers(0, 4, size=4))
        starts.update(obs[dones].tolist())
    assert starts == FROZEN_STARTS


def test_make_with_exploring_starts():
    grid = make_with_exploring_starts("GridWorld4x3-v0")
    assert isinstance(grid.unwrapped, envs.GridWorldEnv)
    assert grid.unwrapped.exploring_starts is True
    assert not isinstance(grid, ExploringStarts)
    lake = make_with_exploring_starts("FrozenLake-v1", is_slippery=False)
    assert isinstance(lake, ExploringStarts)
    assert len(lake.unwrapped.P[0][1]) == 1  # the kwargs reached gym.make: moves are deterministic
    assert set(sample_starts(lake, 300)) == FROZEN_STARTS
    cart = make_with_exploring_starts("CartPole-v1")  # unsupported: returned as made
    assert not isinstance(cart, ExploringStarts)
    assert cart.spec.id == "CartPole-v1"
