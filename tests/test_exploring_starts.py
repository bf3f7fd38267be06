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
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env

import envs
from sb3_mc import ExploringStarts, MonteCarloControl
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


def test_blackjack_starts_cover_every_hand_the_player_can_face():
    # Not only Example 5.3's sums 12-21: the hands of 4-11 occur in Gymnasium's own deal, and a policy learnt
    # without them would stick on 4 there.
    env = ExploringStarts(gym.make("Blackjack-v1"))
    env.reset(seed=0)
    base = env.unwrapped
    seen = Counter()
    n = 28_000
    for _ in range(n):
        obs, _ = env.reset()
        assert obs == (sum_hand(base.player), base.dealer[0], usable_ace(base.player))
        assert obs == base._get_obs()
        assert len(base.dealer) == 2
        assert sorted(base.player) != [1, 10]  # never a natural: hands reached in play are not naturals
        seen[obs] += 1
    hands = {(t, d, a) for t in range(4, 22) for d in range(1, 11) for a in (0, 1) if a == 0 or t >= 12}
    assert set(seen) == hands  # hard 4-21 and soft 12-21 against every dealer card: 280 states
    expected = n / len(hands)  # 100 each; the binomial standard deviation is about 10
    assert all(abs(c - expected) < 50 for c in seen.values())
    _, reward, terminated, _, _ = env.step(0)  # stick ends the hand
    assert terminated and reward in (-1.0, 0.0, 1.0)


def test_blackjack_example_5_3_starts_through_start_states():
    book = [(t, d, a) for t in range(12, 22) for d in range(1, 11) for a in (0, 1)]
    env = ExploringStarts(gym.make("Blackjack-v1"), start_states=book)
    assert {o[0] for o in sample_starts(env, 3000)} == set(range(12, 22))
    with pytest.raises(ValueError, match="not states the agent can face"):
        ExploringStarts(gym.make("Blackjack-v1"), start_states=[(3, 5, 0)])


@pytest.mark.parametrize("env_id", ["FrozenLake-v1", "Blackjack-v1", "Taxi-v4", "GridWorld4x3-v0"])
def test_starts_are_reproducible_with_reset_seed(env_id):
    first = sample_starts(ExploringStarts(gym.make(env_id)), 40, seed=123)
    second = sample_starts(ExploringStarts(gym.make(env_id)), 40, seed=123)
    other = sample_starts(ExploringStarts(gym.make(env_id)), 40, seed=124)
    assert first == second
    assert first != other


class ForeignWalk(gym.Env):
    """A 7-state walk written like a third-party env: no `P`, no `s`, its own state attribute, one start (3).

    Action 1 moves right, 0 left; leaving at the right pays +1, at the left 0, and ends the episode.
    """

    def __init__(self) -> None:
        self.observation_space = gym.spaces.Discrete(7)
        self.action_space = gym.spaces.Discrete(2)
        self.position = 3

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.position = 3
        return self.position, {}

    def step(self, action):
        self.position += 1 if int(action) == 1 else -1
        if self.position in (-1, 7):
            return (0 if self.position < 0 else 6), float(self.position == 7), True, False, {}
        return self.position, 0.0, False, False, {}


def put_walk_at(env: gym.Env, obs: int) -> None:
    env.unwrapped.position = int(obs)


def test_unsupported_env_raises_listing_what_is_supported():
    with pytest.raises(ValueError) as info:
        ExploringStarts(ForeignWalk())
    message = str(info.value)
    for name in ("FrozenLake", "CliffWalking", "Taxi", "Blackjack", "set_state", "start_states"):
        assert name in message
    with pytest.raises(ValueError, match="unsupported observation space"):
        ExploringStarts(gym.make("CartPole-v1"))


def test_any_env_with_a_state_setter():
    env = ExploringStarts(ForeignWalk(), set_state=put_walk_at)
    np.testing.assert_array_equal(env.start_states, np.arange(7))  # every observation by default
    starts = Counter(sample_starts(env, 1400))
    assert set(starts) == set(range(7)) and all(abs(c - 200) < 60 for c in starts.values())
    for _ in range(20):
        obs, _ = env.reset()
        assert env.unwrapped.position == obs  # the env really is in the state it reports
        nxt, *_ = env.step(1)
        assert nxt == min(obs + 1, 6)
    chosen = ExploringStarts(ForeignWalk(), set_state=put_walk_at, start_states=[1, 5])
    assert set(sample_starts(chosen, 200)) == {1, 5}
    assert chosen.reset(options={"start": 5})[0] == 5
    with pytest.raises(ValueError, match="not one of this wrapper's start states"):
        chosen.reset(options={"start": 2})


def test_state_setter_starts_are_reproducible():
    def starts(seed):
        return sample_starts(ExploringStarts(ForeignWalk(), set_state=put_walk_at), 30, seed=seed)

    assert starts(5) == starts(5) and starts(5) != starts(6)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"set_state": "position"}, "set_state must be a callable"),
        ({"set_state": put_walk_at, "start_states": []}, "start_states is empty"),
        ({"set_state": put_walk_at, "start_states": [9]}, "not an observation"),
        ({"set_state": put_walk_at, "start_states": [1.5]}, "not an observation"),
    ],
)
def test_bad_state_setter_arguments_raise(kwargs, message):
    with pytest.raises(ValueError, match=message):
        ExploringStarts(ForeignWalk(), **kwargs)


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
    cart = make_with_exploring_starts("CartPole-v1")  # not tabular: returned as made, the algorithm refuses it
    assert not isinstance(cart, ExploringStarts)
    assert cart.spec.id == "CartPole-v1"


def test_make_with_exploring_starts_warns_when_it_cannot_randomise():
    if "SB3MCForeignWalk-v0" not in gym.registry:
        gym.register(id="SB3MCForeignWalk-v0", entry_point=ForeignWalk, max_episode_steps=50)
    with pytest.warns(UserWarning, match="without random starts") as record:
        env = make_with_exploring_starts("SB3MCForeignWalk-v0")
    assert not isinstance(env, ExploringStarts)
    message = str(record[0].message)
    assert "set_state" in message and "epsilon" in message  # what the user can do about it


class EpisodeStarts(BaseCallback):
    """The first state of every episode that begins during `learn` (after an end, or a cut of a looping one)."""

    def __init__(self) -> None:
        super().__init__()
        self.starts: list[int] = []

    def _on_step(self) -> bool:
        self.starts += np.asarray(self.locals["new_obs"])[self.locals["starts"]].tolist()
        return True


@pytest.mark.parametrize(("env_id", "start"), [("GridWorld4x3-v0", 8), ("FrozenLake-v1", 0)])
def test_a_model_made_from_an_id_starts_at_random_only_while_it_learns(env_id, start, tmp_path):
    # Outside learn, model.get_env() is what evaluate_policy and an enjoy loop play: it starts where the env does.
    model = MonteCarloControl("TabularPolicy", env_id, exploring_starts=True, seed=0)
    watch = EpisodeStarts()
    model.learn(20_000, callback=watch)
    assert len(set(watch.starts)) >= 6
    assert {int(model.get_env().reset()[0]) for _ in range(30)} == {start}
    model.save(tmp_path / "mc")
    loaded = MonteCarloControl.load(tmp_path / "mc", env=env_id)
    assert {int(loaded.get_env().reset()[0]) for _ in range(30)} == {start}
    watch = EpisodeStarts()
    loaded.learn(20_000, callback=watch)
    assert len(set(watch.starts)) >= 6
    assert {int(loaded.get_env().reset()[0]) for _ in range(30)} == {start}


def test_an_env_given_with_random_starts_keeps_them_outside_learn():
    model = MonteCarloControl("TabularPolicy", ExploringStarts(gym.make("FrozenLake-v1")), seed=0)
    model.learn(1_000)
    assert {int(model.get_env().reset()[0]) for _ in range(200)} == FROZEN_STARTS  # the user's own choice


WALK_P = {
    s: {
        a: [(1.0, s, 0.0, True)]
        if s in (0, 4)
        else [(1.0, s + 2 * a - 1, float(s + 2 * a - 1 == 4), s + 2 * a - 1 in (0, 4))]
        for a in (0, 1)
    }
    for s in range(5)
}


class WalkInS(gym.Env):
    """A 5-state walk with a toy-text model, its state in `s`, started in the middle, and no initial_state_distrib."""

    observation_space, action_space, P = gym.spaces.Discrete(5), gym.spaces.Discrete(2), WALK_P

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.s = 2
        return 2, {}

    def step(self, action):
        _, self.s, reward, terminated = self.P[self.s][int(action)][0]
        return self.s, reward, terminated, False, {}


class WalkInPos(WalkInS):
    """The same walk keeping its state in `pos`: setting `s` would not move it."""

    def reset(self, *, seed=None, options=None):
        gym.Env.reset(self, seed=seed)
        self.pos = 2
        return 2, {}

    def step(self, action):
        _, self.pos, reward, terminated = self.P[self.pos][int(action)][0]
        return self.pos, reward, terminated, False, {}


def test_a_model_env_without_initial_state_distrib_starts_from_where_its_reset_puts_it():
    env = ExploringStarts(WalkInS())
    assert env.start_states.tolist() == [1, 2, 3]  # reachable from its own start (2), not from state 0
    assert set(sample_starts(env, 200)) == {1, 2, 3}
    env.reset(options={"start": 3})
    assert env.step(1)[:3] == (4, 1.0, True)  # the env really is where the wrapper put it


@pytest.mark.parametrize(
    ("env", "message"),
    [
        (WalkInPos(), r"does not keep its state in unwrapped.s .*set_state"),
        (
            gym.wrappers.TransformObservation(WalkInS(), lambda o: o + 10, gym.spaces.Discrete(5, start=10)),
            r"observations Discrete\(5, start=10\) are not P's states 0..4",
        ),
    ],
)
def test_a_model_env_the_wrapper_cannot_place_is_refused(env, message):
    with pytest.raises(ValueError, match=message):
        ExploringStarts(env)
