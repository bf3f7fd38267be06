"""Per-copy `get_attr`, `set_attr` and `env_method` of the native VecEnvs, checked against DummyVecEnv.

Modelled on Stable-Baselines3's own VecEnv tests: each native VecEnv (`GridWorldVecEnv`, `BlackjackVecEnv`)
is driven side by side with a DummyVecEnv of the scalar env it copies (`gym.make("GridWorld4x3-v0")`,
`gym.make("Blackjack-v1")`), and what they answer must agree, for every form `indices` takes.
"""

from __future__ import annotations

import copy
import pickle
import re

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.vec_env import DummyVecEnv
from world_facts import DOWN, EYE, LEFT, RIGHT, START, UP

import envs  # noqa: F401  (registers the grid worlds)
from envs import BlackjackVecEnv, GridWorldEnv, GridWorldVecEnv
from envs.running_info import RUNNING_INFO

N = 3
GAMES = ("grid", "blackjack")
STICK, HIT = 0, 1
SOFT_13 = (13, 2, 1)  # Figure 5.3's hand: hitting it never busts


def native_env(game: str, **kwargs) -> GridWorldVecEnv | BlackjackVecEnv:
    if game == "grid":
        return GridWorldVecEnv(N, seed=0, **kwargs)
    return BlackjackVecEnv(N, seed=0, **kwargs)


def dummy_env(game: str, **kwargs) -> DummyVecEnv:
    env_id = "GridWorld4x3-v0" if game == "grid" else "Blackjack-v1"
    return DummyVecEnv([lambda: gym.make(env_id, **kwargs) for _ in range(N)])


def both(game: str, **kwargs) -> tuple[GridWorldVecEnv | BlackjackVecEnv, DummyVecEnv]:
    """A native VecEnv and the DummyVecEnv of its scalar env, both reset (gym.make's envs need it to render)."""
    native, dummy = native_env(game, **kwargs), dummy_env(game, **kwargs)
    native.reset()
    dummy.seed(0)
    dummy.reset()
    return native, dummy


def for_dummy(indices):
    """DummyVecEnv takes a Python int but not a numpy one (it tries to iterate it); the native VecEnvs take both."""
    return int(indices) if isinstance(indices, np.integer) else indices


INDICES = [None, 1, -1, [0, 2], [2, 0], range(1, 3), np.int64(2), [np.int64(0), np.int64(1)], np.array([2, 1]), []]
INDEX_IDS = ["None", "int", "negative", "list", "reversed", "range", "numpy-int", "numpy-ints", "array", "empty"]
SHARED = {
    "grid": ["render_mode", "observation_space", "action_space", "exploring_starts", "nrow", "ncol", "P", "metadata"],
    "blackjack": ["render_mode", "observation_space", "action_space", "sab", "natural", "spec"],
}


# --------------------------------------------------------------------------------------------- get_attr
@pytest.mark.parametrize("game", GAMES)
@pytest.mark.parametrize("indices", INDICES, ids=INDEX_IDS)
def test_per_copy_attributes_and_indices_as_dummy_vec_env(game, indices):
    native, dummy = both(game)
    for vec in (native, dummy):
        for i in range(N):
            vec.set_attr("tag", f"copy {i}", indices=i)
    assert native.get_attr("tag", indices) == dummy.get_attr("tag", for_dummy(indices))
    assert native.env_method("get_wrapper_attr", "tag", indices=indices) == dummy.env_method(
        "get_wrapper_attr", "tag", indices=for_dummy(indices)
    )
    for vec, idx in ((native, indices), (dummy, for_dummy(indices))):
        vec.set_attr("tag", "changed", indices=idx)
    assert native.get_attr("tag") == dummy.get_attr("tag")


@pytest.mark.parametrize("game", GAMES)
@pytest.mark.parametrize("indices", INDICES, ids=INDEX_IDS)
def test_shared_attributes_as_dummy_vec_env(game, indices):
    native, dummy = both(game)
    for name in SHARED[game]:
        assert native.get_attr(name, indices) == dummy.get_attr(name, for_dummy(indices)), name


@pytest.mark.parametrize("game", GAMES)
@pytest.mark.parametrize(
    ("indices", "error"),
    [([N], IndexError), ([-N - 1], IndexError), ([1.0], TypeError), ([True], TypeError), ("0", TypeError)],
    ids=["too-large", "too-negative", "float", "bool", "string"],
)
def test_bad_indices_are_refused(game, indices, error):
    native = native_env(game)
    with pytest.raises(error, match="index|indices"):
        native.get_attr("render_mode", indices)
    with pytest.raises(error, match="index|indices"):
        native.set_attr("tag", 1, indices)


def test_grid_world_state_and_last_action_per_copy_as_dummy_vec_env():
    native, dummy = both("grid", transition=EYE)
    assert native.get_attr("s") == dummy.get_attr("s") == [START] * N
    assert native.get_attr("lastaction") == dummy.get_attr("lastaction") == [None] * N
    actions = np.array([UP, RIGHT, LEFT])
    obs, *_ = native.step(actions)
    dummy_obs, *_ = dummy.step(actions)
    assert obs.tolist() == dummy_obs.tolist() == native.get_attr("s") == dummy.get_attr("s") == [4, 9, START]
    assert native.get_attr("lastaction") == dummy.get_attr("lastaction") == [UP, RIGHT, LEFT]
    assert native.get_attr("lastaction", indices=[np.int64(2)]) == [LEFT]
    actions[:] = DOWN  # the caller reusing its action array does not change what the copies did
    assert native.get_attr("lastaction") == [UP, RIGHT, LEFT]


def test_grid_world_last_action_is_none_after_an_episode_ends_as_dummy_vec_env():
    native, dummy = both("grid", transition=EYE, start=(0, 2))
    for vec in (native, dummy):
        _, _, dones, _ = vec.step(np.array([RIGHT, LEFT, DOWN]))  # copy 0 enters +1 and starts again
        assert dones.tolist() == [True, False, False]
    assert native.get_attr("lastaction") == dummy.get_attr("lastaction") == [None, LEFT, DOWN]


def test_grid_world_spec_makes_the_copy_as_a_scalar_env():
    native = GridWorldVecEnv(N, max_episode_steps=50, exploring_starts=True, step_reward=-0.1, render_mode="ansi")
    spec = native.get_attr("spec", indices=0)[0]
    scalar = gym.make(spec)
    assert scalar.spec.max_episode_steps == 50
    assert scalar.unwrapped.exploring_starts is True and scalar.unwrapped.render_mode == "ansi"
    assert scalar.unwrapped.P == native.P
    assert native.get_attr("step_reward") == [-0.1] * N  # the world's parameters are read from its layout


def test_blackjack_observation_per_table():
    native = BlackjackVecEnv(N, seed=1)
    obs = native.reset()
    assert native.get_attr("observation") == [tuple(int(p[i]) for p in obs) for i in range(N)]
    assert native.get_attr("spec", indices=0)[0] == gym.spec("Blackjack-v1")
    assert BlackjackVecEnv(N, start_states=[SOFT_13]).get_attr("spec") == [None] * N  # no registered env deals so


# ------------------------------------------------------------------------------ set_attr of new attributes
@pytest.mark.parametrize("game", GAMES)
def test_new_attribute_on_one_copy_as_dummy_vec_env(game):
    native, dummy = both(game)
    for vec in (native, dummy):
        assert not vec.has_attr("x")
        vec.set_attr("x", 1, indices=[1])
        assert vec.get_attr("x", indices=[1]) == [1]
        assert vec.env_method("get_wrapper_attr", "x", indices=1) == [1]
        assert vec.env_method("has_wrapper_attr", "x") == [False, True, False]
        assert not vec.has_attr("x")
        for indices in (None, [0], [2, 1]):
            with pytest.raises(AttributeError, match="'x'"):
                vec.get_attr("x", indices=indices)
        vec.set_attr("x", 2)
        assert vec.get_attr("x") == [2] * N and vec.has_attr("x")


@pytest.mark.parametrize("game", GAMES)
def test_set_wrapper_attr_without_force_as_dummy_vec_env(game):
    native, dummy = both(game)
    assert native.env_method("set_wrapper_attr", "y", 1, force=False) == [False] * N
    assert dummy.env_method("set_wrapper_attr", "y", 1, force=False) == [False] * N
    assert not native.has_attr("y")
    assert native.env_method("set_wrapper_attr", "y", 1, indices=[0]) == [True]
    assert native.get_attr("y", indices=0) == [1]


@pytest.mark.parametrize("game", GAMES)
def test_per_copy_attributes_survive_copies_of_the_vec_env(game):
    native = native_env(game)
    native.set_attr("x", "mine", indices=[2])
    native.reset()
    for made in (copy.deepcopy(native), pickle.loads(pickle.dumps(native))):
        assert made.get_attr("x", indices=2) == ["mine"]
        with pytest.raises(AttributeError, match="'x'"):
            made.get_attr("x", indices=0)
        made.set_attr("x", "theirs", indices=[2])
        assert native.get_attr("x", indices=2) == ["mine"]


# ------------------------------------------------------------------------------- moving copies: set_wrapper_attr
def test_grid_world_set_wrapper_attr_moves_the_copies_as_dummy_vec_env():
    native, dummy = both("grid", transition=EYE)
    assert native.env_method("set_wrapper_attr", "s", 4, indices=[0, 1]) == [True, True]
    assert dummy.env_method("set_wrapper_attr", "s", 4, indices=[0, 1]) == [True, True]
    assert native.get_attr("s") == dummy.get_attr("s") == [4, 4, START]
    actions = np.array([UP, RIGHT, UP])  # 4 -> 0; 4 bumps into the obstacle; 8 -> 4
    obs, *_ = native.step(actions)
    dummy_obs, *_ = dummy.step(actions)
    assert obs.tolist() == dummy_obs.tolist() == [0, 4, 4]


def test_grid_world_set_attr_of_the_state_moves_the_copies():
    # DummyVecEnv's set_attr sets the attribute on the outermost wrapper, so on gym.make's envs it hides `s`
    # without moving the robot; on the bare GridWorldEnv it moves it, and so does the native VecEnv.
    native = GridWorldVecEnv(N, seed=0, transition=EYE)
    bare = DummyVecEnv([lambda: GridWorldEnv(transition=EYE) for _ in range(N)])
    for vec in (native, bare):
        vec.reset()
        vec.set_attr("s", 10, indices=range(1, 3))
        assert vec.get_attr("s") == [START, 10, 10]
        obs, *_ = vec.step(np.array([RIGHT, RIGHT, UP]))
        assert obs.tolist() == [9, 11, 6]


def test_grid_world_set_state_mid_episode_keeps_the_episode():
    native = GridWorldVecEnv(1, seed=0, transition=EYE, max_episode_steps=3)
    native.reset()
    native.step(np.array([LEFT]))
    native.set_attr("s", 2)
    _, rewards, dones, infos = native.step(np.array([RIGHT]))
    assert dones[0] and rewards[0] == 1.0
    assert infos[0]["episode"]["l"] == 2 and infos[0]["episode"]["r"] == pytest.approx(0.96)


def test_blackjack_set_wrapper_attr_moves_the_tables():
    native, dummy = both("blackjack")
    assert native.env_method("set_wrapper_attr", "observation", SOFT_13, indices=[0, 1]) == [True, True]
    assert dummy.env_method("set_wrapper_attr", "observation", SOFT_13, indices=[0, 1]) == [True, True]
    third = native.get_attr("observation", indices=2)[0]
    assert native.get_attr("observation") == [SOFT_13, SOFT_13, third]
    obs, rewards, dones, infos = native.step(np.array([HIT, STICK, STICK]))
    assert not dones[0] and int(obs[1][0]) == 2  # a soft 13 that hits never busts; the dealer still shows a 2
    assert dones[1] and infos[1]["terminal_observation"] == SOFT_13
    assert dones[2] and infos[2]["terminal_observation"] == third


def test_blackjack_set_attr_of_a_hand_is_played_from():
    native = BlackjackVecEnv(2_000, seed=3, sab=False, natural=True)
    native.reset()
    native.set_attr("observation", (21, 10, 0))  # a hard 21 always busts on a hit
    assert set(native.get_attr("observation")) == {(21, 10, 0)}
    _, rewards, dones, _ = native.step(np.ones(native.num_envs, dtype=int))
    assert dones.all() and set(rewards.tolist()) == {-1.0}
    native.set_attr("observation", (21, 1, 1), indices=np.arange(native.num_envs))  # placed: not a natural
    _, rewards, _, _ = native.step(np.zeros(native.num_envs, dtype=int))
    assert set(rewards.tolist()) == {0.0, 1.0}  # a natural's win would pay 1.5


# ------------------------------------------------------------------------------------ env_method("render")
@pytest.mark.parametrize("render_mode", ["rgb_array", "ansi"])
def test_grid_world_render_draws_each_copy_as_dummy_vec_env(render_mode):
    native, dummy = both("grid", render_mode=render_mode)
    for vec in (native, dummy):
        vec.env_method("set_wrapper_attr", "s", 0, indices=[0])
        vec.env_method("set_wrapper_attr", "s", 6, indices=[1, 2])
    pictures, dummy_pictures = native.env_method("render"), dummy.env_method("render")
    assert len(pictures) == N
    for picture, expected in zip(pictures, dummy_pictures, strict=True):
        assert np.array_equal(picture, expected)
    assert not np.array_equal(pictures[0], pictures[1]) and np.array_equal(pictures[1], pictures[2])
    last, first = native.env_method("render", indices=[2, 0])
    assert np.array_equal(last, pictures[2]) and np.array_equal(first, pictures[0])
    if render_mode == "rgb_array":
        for image, picture in zip(native.get_images(), pictures, strict=True):
            assert np.array_equal(image, picture)


def test_grid_world_render_without_a_render_mode_warns_as_dummy_vec_env():
    native, dummy = both("grid")
    for vec in (native, dummy):
        with pytest.warns(UserWarning, match="render"):
            assert vec.env_method("render", indices=[0, 1]) == [None, None]


# ------------------------------------------------------------------------------------------- refusals
def assert_unchanged_by(env, call) -> None:
    """`call` raised (checked by the caller); the copies' states and shared attributes are as they were."""
    names = [*SHARED[env_game(env)], "s" if isinstance(env, GridWorldVecEnv) else "observation"]
    before = {name: env.get_attr(name) for name in names}
    call()
    assert {name: env.get_attr(name) for name in names} == before


def env_game(env) -> str:
    return "grid" if isinstance(env, GridWorldVecEnv) else "blackjack"


FIXED = [  # (game, attribute, what the message says to do instead)
    ("grid", "layout", r"GridWorldVecEnv\(n_envs, rows=.*step_reward="),
    ("grid", "P", "the world all 3 copies share"),
    ("grid", "step_reward", r"GridWorldVecEnv\(n_envs, rows=.*step_reward="),
    ("grid", "observation_space", "the world all 3 copies share"),
    ("grid", "exploring_starts", r"exploring_starts=\.\.\..*set_attr\('s', state"),
    ("grid", "render_mode", r"GridWorldVecEnv\(n_envs, render_mode=\.\.\.\)"),
    ("grid", "lastaction", r"only step\(\) sets it"),
    ("grid", "nrow", "the world all 3 copies share"),
    ("grid", "render", r"a method of every copy \(GridWorldCopy.render\)"),
    ("grid", "np_random", r"one generator; reseed it with seed\(n\)"),
    ("blackjack", "sab", r"BlackjackVecEnv\(n_envs, sab=\.\.\., natural="),
    ("blackjack", "natural", "rules and settings all 3 tables share"),
    ("blackjack", "P", "rules and settings all 3 tables share"),
    ("blackjack", "start_states", r"start_states=\[\.\.\.\].*set_attr\('observation'"),
    ("blackjack", "exploring_starts", r"exploring_starts=True.*set_options\(\{'start'"),
    ("blackjack", "render", r"a method of every copy \(BlackjackTable.render\)"),
]


@pytest.mark.parametrize(("game", "name", "advice"), FIXED)
@pytest.mark.parametrize("how", ["set_attr", "set_wrapper_attr"])
def test_shared_attributes_cannot_be_set_per_copy(game, name, advice, how):
    env = native_env(game)
    env.reset()

    def call():
        with pytest.raises(AttributeError, match=f"{type(env).__name__}: '{name}' cannot be set per copy: .*{advice}"):
            if how == "set_attr":
                env.set_attr(name, None, indices=[1])
            else:
                env.env_method("set_wrapper_attr", name, None)

    assert_unchanged_by(env, call)


@pytest.mark.parametrize(
    ("game", "name", "value"),
    [
        ("grid", "s", 5),
        ("grid", "s", 3),
        ("grid", "s", 1.0),
        ("blackjack", "observation", (22, 1, 0)),
        ("blackjack", "observation", (13, 2)),
        ("blackjack", "observation", (11, 5, 1)),
    ],
)
def test_states_that_are_not_starts_are_refused(game, name, value):
    env = native_env(game)
    env.reset()

    def call():
        with pytest.raises(ValueError, match=f"start state {re.escape(repr(value))}"):
            env.set_attr(name, value, indices=[0, 2])

    assert_unchanged_by(env, call)


@pytest.mark.parametrize("game", GAMES)
@pytest.mark.parametrize(("method", "args"), [("reset", ()), ("step", (1,))])
def test_reset_and_step_of_one_copy_are_refused(game, method, args):
    env = native_env(game)
    env.reset()

    def call():
        with pytest.raises(AttributeError, match=rf"call {method}\(\) on the {type(env).__name__} itself"):
            env.env_method(method, *args, indices=[0])

    assert_unchanged_by(env, call)


@pytest.mark.parametrize(("game", "hint"), [("grid", "$"), ("blackjack", "not as Blackjack-v1's card lists")])
def test_missing_attributes_name_the_copy_and_the_attribute(game, hint):
    env = native_env(game)
    with pytest.raises(AttributeError, match=f"copy 1 of {type(env).__name__} has no attribute 'player'.*{hint}"):
        env.get_attr("player", indices=[1, 0])


def test_blackjack_tables_are_not_drawn():
    env = native_env("blackjack")
    with pytest.raises(NotImplementedError, match=r"render: BlackjackVecEnv draws no tables.*get_attr\('observation'"):
        env.env_method("render", indices=[2])


def test_the_running_info_is_shared_by_both_vec_envs():
    for env in (GridWorldVecEnv(2, seed=0, transition=EYE), BlackjackVecEnv(2, seed=0, start_states=[SOFT_13])):
        env.reset()
        *_, infos = env.step(np.array([LEFT, LEFT]) if isinstance(env, GridWorldVecEnv) else np.array([HIT, HIT]))
        assert infos[0] is RUNNING_INFO and infos[1] is RUNNING_INFO
        with pytest.raises(TypeError, match="copy it first"):
            infos[0]["x"] = 1
