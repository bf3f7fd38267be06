"""Bad input to the envs: a ValueError that names the argument and says what is allowed, before anything changes.

One table per constructor and method of `GridWorldEnv`, `GridWorldVecEnv` and `BlackjackVecEnv`; for the methods,
the env that refused a call must play on exactly as a twin that never got it. Then what is still accepted (numpy
integers, repeated cells), the bounds (rewards, time limits) and the memory checks, with the memory available
fixed so that they do not depend on the machine.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from world_facts import BAD, EYE, GOOD, OBSTACLE, RIGHT, START

import envs
import envs.memory
from envs import BlackjackVecEnv, GridWorldEnv, GridWorldVecEnv
from envs.checks import LONGEST_EPISODE, REWARD_LIMIT
from envs.layout import DEFAULT_TRANSITION

NAN, INF = float("nan"), float("inf")
GRID_ACTIONS, BLACKJACK_ACTIONS = 4, 2
GIB = 2**30


def cases(name: str, values: list, match: str | None = None) -> list:
    """pytest params `({name: value}, match)` with readable ids."""
    return [pytest.param({name: v}, match or name, id=f"{name}={v!r}"[:60]) for v in values]


# --------------------------------------------------------------------------------- GridWorldEnv(...)
GRID_WORLD_CASES = [
    *cases("exploring_starts", ["no", "True", 0, 1, None, np.int64(1), 1.0]),
    *cases("obstacles", [[(1.5, 1)], [(True, 1)], [("1", "1")], [(np.float64(1), 1)], [None], [(1, 1, 1)]]),
    *cases("obstacles", [5, "ab", {(1, 1): 2}, (1, 1), [np.array(1)]]),
    pytest.param({"obstacles": [(1.0, 1)]}, "obstacles.*integers", id="obstacles=[(1.0, 1)] (integral float)"),
    *cases("terminals", [{(0.7, 3.2): 1.0}, [(0, 3, "1")], 5, "abc", {(0, 3): True}, {(0, 3): None}]),
    *cases("terminals", [{(0, 3): 1e308}, {(0, 3): INF}, {(0, 3): NAN}, {(0, 3): [1.0]}, {(True, 3): 1.0}]),
    *cases("terminals", [(0, 3, 1.0), [(0, 3)], [(0, 3, 1.0, 2.0)], [(0.0, 3, 1.0)], {(0, 3): 1 + 0j}]),
    pytest.param({"terminals": [(0, 3, 1.0), (0, 3, -1.0)]}, r"terminal \(0, 3\) is listed twice", id="terminal twice"),
    *cases("start", [(0.5, 0), 3, "20", (2, 0, 0), (2.0, 0), (True, 0), [np.float64(2), 0], (np.int64(2),)]),
    *cases("step_reward", [None, "x", "1", True, np.True_, NAN, INF, -INF, 1e308, -1.5e20, [1.0], 1j]),
    *cases("transition", [[["0.25"] * 4] * 4, [[True, False, False, False]] * 4, np.eye(4) + 0j, "abcd"]),
    *cases("transition", [[[1], [1, 0]], [[None] * 4] * 4, 5, np.eye(4, dtype=bool)]),
    *cases("rows", [2.0, True, "3", None, 0, -1, np.float64(3)]),
    *cases("cols", [4.0, False, "4", None, 0]),
    *cases("render_mode", ["video", 1, ["ansi"], "", "RGB_ARRAY"]),
    pytest.param({"terminals": []}, "the world has no terminal cell", id="no terminal"),
    pytest.param(
        {"rows": 3, "cols": 3, "terminals": [(0, 2, 1.0)], "obstacles": [(1, 0), (2, 1)], "start": (2, 0)},
        r"no terminal can be reached from the start \(2, 0\)",
        id="start walled in",
    ),
    pytest.param(
        {"rows": 2, "cols": 3, "terminals": [(0, 2, 1.0)], "obstacles": [(0, 1), (1, 1)]},
        r"no terminal can be reached from the start \(1, 0\)",
        id="terminal walled off",
    ),
    pytest.param(
        {"transition": [[1, 0, 0, 0]] * 4},  # every command moves up: the +1 and -1 of column 3 are out of reach
        r"no terminal can be reached from the start \(2, 0\)",
        id="moves that never reach a terminal",
    ),
]


@pytest.mark.parametrize(("kwargs", "match"), GRID_WORLD_CASES)
def test_grid_world_refuses(kwargs, match):
    with pytest.raises(ValueError, match=match):
        GridWorldEnv(**kwargs)


@pytest.mark.parametrize(("kwargs", "match"), GRID_WORLD_CASES)
def test_grid_world_vec_env_refuses_the_same_world(kwargs, match):
    with pytest.raises(ValueError, match=match):
        GridWorldVecEnv(2, **kwargs)


# ------------------------------------------------------------------------------ GridWorldVecEnv(...)
@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        *cases("n_envs", [0, -1, 1.5, "2", None, True, np.float64(2)]),
        *cases("seed", [1.5, "x", NAN, -1, True, [1, 2], np.float64(1), np.int64(-3)]),
        *cases("max_episode_steps", [0, -1, 2.5, True, "x", LONGEST_EPISODE + 1, np.float64(10), [5]]),
        *cases("render_mode", ["human", "video", ["ansi"]]),
        pytest.param({"colz": 3}, r"colz.*rows, cols", id="unknown world argument"),
    ],
)
def test_grid_world_vec_env_constructor_refuses(kwargs, match):
    kwargs = {"n_envs": 2, **kwargs}
    with pytest.raises(ValueError, match=match):
        GridWorldVecEnv(**kwargs)


# ------------------------------------------------------------------------------ BlackjackVecEnv(...)
@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        *cases("n_envs", [0, 2.0, True, "4", None]),
        *cases("seed", [1.5, "x", NAN, -1, False, [1]]),
        *cases("exploring_starts", ["no", 1, None]),
        *cases("sab", [1, "yes", None]),
        *cases("natural", [0, "no"]),
        *cases("start_states", [[(13, 2, True)], [(13, 2, 1.0)], [("13", 2, 1)], [None], [5]], "start state"),
        *cases("start_states", [{(13, 2, 1): 1.0}, 13, "13,2,1", [], (13, 2, 1)]),
    ],
)
def test_blackjack_vec_env_constructor_refuses(kwargs, match):
    kwargs = {"n_envs": 2, **kwargs}
    with pytest.raises(ValueError, match=match):
        BlackjackVecEnv(**kwargs)


# ------------------------------------------------------------------------- GridWorldEnv.step / reset
def scalar_state(env: GridWorldEnv) -> tuple:
    return env.s, env.lastaction, env.np_random.bit_generator.state, env.np_random_seed


@pytest.mark.parametrize(
    "action", ["1", 1.0, True, False, np.True_, np.float64(1.0), None, 1.5, 4, -1, np.array([1]), 2**70, (1,), [1]]
)
def test_grid_world_step_refuses_and_changes_nothing(action):
    env = GridWorldEnv()
    env.reset(seed=0)
    env.step(RIGHT)
    before = scalar_state(env)
    with pytest.raises(ValueError, match=r"action must be an integer 0-3 \(0 UP"):
        env.step(action)
    assert scalar_state(env) == before


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        *cases("seed", [1.5, "x", -1, NAN, True, np.float64(1), [1]]),
        *cases("options", ["x", 5, {"begin": 2}, ["start"], {"start": 2, "seed": 1}]),
        *cases("options", [{"start": True}, {"start": 5}, {"start": 2.0}, {"start": "2"}], "start state"),
    ],
)
def test_grid_world_reset_refuses_and_changes_nothing(kwargs, match):
    env = GridWorldEnv(exploring_starts=True)
    env.reset(seed=3)
    env.step(RIGHT)
    before = scalar_state(env)
    with pytest.raises(ValueError, match=match):
        env.reset(**{"seed": 7, **kwargs})  # the valid seed of a refused call is not used either
    assert scalar_state(env) == before


# ------------------------------------------------------------------- the VecEnvs' step / seed / options
def per_copy_state(env) -> list:
    if isinstance(env, GridWorldVecEnv):
        return [env.get_attr("s"), env.get_attr("lastaction")]
    return [env.get_attr("observation")]


def plain(value):
    """Arrays, tuples of arrays and infos as comparable Python values (without the wall-clock "t")."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, tuple):
        return tuple(plain(v) for v in value)
    if isinstance(value, list):
        return [plain(v) for v in value]
    if isinstance(value, dict):
        return {k: plain(v) for k, v in value.items() if k != "t"}
    return value


def play_on(env, n_actions: int) -> list:
    """What the env does next: its copies' state, steps, an explicit reset (seeds and options apply), more steps."""
    rng = np.random.default_rng(1)
    record = per_copy_state(env)
    for i in range(24):
        if i == 12:
            record.append(plain(env.reset()))
        record.append(plain(env.step(rng.integers(0, n_actions, size=env.num_envs))))
    return record


def assert_refusal_changes_nothing(make, n_actions: int, bad_call, match: str) -> None:
    env, twin = make(), make()
    for vec in (env, twin):
        vec.set_options({"start": START} if isinstance(vec, GridWorldVecEnv) else {"start": (13, 2, 1)})
        vec.reset()
        vec.step(np.ones(vec.num_envs, dtype=np.int64))
        vec.seed(11)  # pending: a refused seed() must not replace it
    with pytest.raises(ValueError, match=match):
        bad_call(env)
    assert play_on(env, n_actions) == play_on(twin, n_actions)


BAD_ACTIONS = [
    ["0", "1", "2"],
    [0.5, 1, 2],
    [True, False, True],
    None,
    [1.0, 2.0, 0.0],
    [NAN, 0, 0],
    [1, 2**70, 0],
    [[0, 1, 2]],
    "012",
    {0: 1, 1: 1, 2: 1},
    [1 + 0j, 0, 0],
    np.array([0, 1, 1], dtype=object),
    [4, 0, 0],
    [0, -1, 0],
    np.array([0, 2**64 - 1, 0], dtype=np.uint64),
    [0],
    [0, 1, 2, 3],
    np.zeros((3, 2), dtype=int),
]
BAD_SEEDS = [1.5, "x", -1, NAN, True, [1], np.float64(2)]
BAD_OPTIONS = ["x", [1, 2, 3], [{}, {}], {"begin": 2}, [{}, {"start": 2, "seed": 1}, {}]]


def grid_vec() -> GridWorldVecEnv:
    return GridWorldVecEnv(3, seed=0)


def blackjack_vec() -> BlackjackVecEnv:
    return BlackjackVecEnv(3, seed=0)


@pytest.mark.parametrize("actions", BAD_ACTIONS, ids=lambda a: repr(a)[:40])
def test_grid_world_vec_env_step_refuses_and_changes_nothing(actions):
    expected = r"actions must be 3 integers in 0\.\.3 \(0 UP, 1 RIGHT, 2 DOWN, 3 LEFT\)"
    assert_refusal_changes_nothing(grid_vec, GRID_ACTIONS, lambda env: env.step(actions), expected)


@pytest.mark.parametrize("actions", [*BAD_ACTIONS, [2, 0, 0]], ids=lambda a: repr(a)[:40])
def test_blackjack_vec_env_step_refuses_and_changes_nothing(actions):
    expected = r"actions must be 3 integers in 0\.\.1 \(0 stick, 1 hit\)"
    assert_refusal_changes_nothing(blackjack_vec, BLACKJACK_ACTIONS, lambda env: env.step(actions), expected)


@pytest.mark.parametrize("make", [grid_vec, blackjack_vec])
@pytest.mark.parametrize("seed", BAD_SEEDS, ids=repr)
def test_vec_env_seed_refuses_and_changes_nothing(make, seed):
    n_actions = GRID_ACTIONS if make is grid_vec else BLACKJACK_ACTIONS
    assert_refusal_changes_nothing(make, n_actions, lambda env: env.seed(seed), "seed must be None or a non-negative")


@pytest.mark.parametrize("make", [grid_vec, blackjack_vec])
@pytest.mark.parametrize("options", BAD_OPTIONS, ids=repr)
def test_vec_env_set_options_refuses_and_changes_nothing(make, options):
    n_actions = GRID_ACTIONS if make is grid_vec else BLACKJACK_ACTIONS
    assert_refusal_changes_nothing(make, n_actions, lambda env: env.set_options(options), "options")


@pytest.mark.parametrize("start", [5, 3, 12, -1, 2.0, True, "2", (2, 0)], ids=repr)
def test_grid_world_vec_env_bad_start_changes_nothing(start):
    for bad_call in (lambda env: env.set_options([{}, {"start": start}, {}]), lambda env: env.set_attr("s", start)):
        assert_refusal_changes_nothing(grid_vec, GRID_ACTIONS, bad_call, "start state")


@pytest.mark.parametrize("start", [(11, 5, 1), (13, 2, True), (13.0, 2, 1), 13, (13, 2)], ids=repr)
def test_blackjack_vec_env_bad_start_changes_nothing(start):
    for bad_call in (
        lambda env: env.set_options({"start": start}),
        lambda env: env.set_attr("observation", start, indices=[1]),
    ):
        assert_refusal_changes_nothing(blackjack_vec, BLACKJACK_ACTIONS, bad_call, "start state")


# -------------------------------------------------------------------------------- what is accepted
def test_numpy_integer_cells_and_rewards_are_accepted():
    numpy_world = GridWorldEnv(
        obstacles=np.array([[1, 1]]),
        terminals={(np.int64(0), np.uint8(3)): np.float32(1.0), (np.int32(1), 3): np.int64(-1)},
        start=np.array([2, 0]),
        step_reward=np.float64(-0.04),
        transition=np.asarray(DEFAULT_TRANSITION),
    )
    assert numpy_world.layout.kwargs() == GridWorldEnv().layout.kwargs()
    assert numpy_world.P == GridWorldEnv().P
    for eye in (
        np.eye(4, dtype=np.int64),
        np.eye(4, dtype=np.float32),
        [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0] * 3 + [1]],
    ):
        assert GridWorldEnv(transition=eye).P == GridWorldEnv(transition=EYE).P


def test_repeated_obstacles_and_terminals_with_one_reward_are_one_cell():
    repeated = GridWorldEnv(obstacles=[(1, 1), (1, 1)], terminals=[(0, 3, 1.0), (1, 3, -1.0), (0, 3, 1)])
    assert repeated.layout.kwargs() == GridWorldEnv().layout.kwargs()


def test_numpy_integer_seeds_are_accepted():
    scalar, same = GridWorldEnv(), GridWorldEnv()
    scalar.reset(seed=np.int64(7))
    same.reset(seed=7)
    assert scalar.np_random.bit_generator.state == same.np_random.bit_generator.state
    for make in (GridWorldVecEnv, BlackjackVecEnv):
        assert play_on(make(3, seed=np.uint32(5)), 2) == play_on(make(3, seed=5), 2)
        env, twin = make(3), make(3, seed=1)
        assert env.seed(np.int64(9)) == twin.seed(9) == [9, 10, 11]
        env.reset()
        twin.reset()
        assert play_on(env, 2) == play_on(twin, 2)


def test_numpy_integer_actions_are_accepted_alike():
    scalar, vec = GridWorldEnv(transition=EYE), GridWorldVecEnv(1, transition=EYE)
    scalar.reset(seed=0)
    vec.reset()
    for action in (np.uint8(1), np.array(0), np.int32(3)):
        obs = scalar.step(action)[0]
        assert vec.step(np.array([action], dtype=np.asarray(action).dtype))[0].tolist() == [obs]


@pytest.mark.parametrize("reward", [REWARD_LIMIT, -REWARD_LIMIT])
def test_rewards_at_the_limit_give_finite_returns_in_float32(reward):
    env = GridWorldVecEnv(4, seed=0, step_reward=reward, terminals={(0, 3): -reward}, max_episode_steps=1000)
    env.reset()
    total = np.zeros(4, dtype=np.float32)
    for _ in range(1000):
        _, rewards, dones, infos = env.step(np.zeros(4, dtype=np.int64))
        total += rewards
    assert rewards.dtype == np.float32 and np.isfinite(total).all()
    assert all(np.isfinite(np.float32(info["episode"]["r"])) for info in infos if "episode" in info)
    assert LONGEST_EPISODE * REWARD_LIMIT < np.finfo(np.float32).max  # why the bound is what it is


def test_longest_time_limit_is_accepted():
    assert GridWorldVecEnv(1, max_episode_steps=LONGEST_EPISODE).max_episode_steps == LONGEST_EPISODE
    assert GridWorldVecEnv(1, max_episode_steps=np.int64(5)).max_episode_steps == 5


def test_large_allowed_grid_builds_quickly_and_its_model_is_made_on_first_use():
    start = time.perf_counter()
    env = GridWorldEnv(rows=300, cols=300, obstacles=[(0, 1)], terminals={(0, 299): 1.0})
    vec = GridWorldVecEnv(64, rows=300, cols=300, obstacles=[(0, 1)], terminals={(0, 299): 1.0})
    built = time.perf_counter() - start
    assert built < 1.0, f"a 300x300 grid took {built:.2f} s to build"
    vec.reset()
    vec.step(np.ones(64, dtype=np.int64))
    assert env.P is env.P  # made once (about a second for 90,000 states), then kept
    assert env.P[0][RIGHT] == [(0.1, 0, -0.04, False), (0.8, 0, -0.04, False), (0.1, 300, -0.04, False)]
    assert env.P[1] == {a: [(1.0, 1, 0.0, True)] for a in range(4)}  # the obstacle: absorbing, as before
    env.P = {"replaced": True}  # assignable, as the attribute it was
    assert env.P == {"replaced": True}


# ------------------------------------------------------------------------------------------- memory
@pytest.fixture
def machine_with_16_gib(monkeypatch):
    """16 GiB available, so 8 GiB for any one structure, whatever this machine has."""
    monkeypatch.setattr(envs.memory, "available_bytes", lambda: 16 * GIB)


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda: GridWorldVecEnv(400_000_000), r"n_envs=400,000,000.*480,000,000,000 bytes.*allowed: at most about"),
        (lambda: BlackjackVecEnv(400_000_000), r"n_envs=400,000,000.*bytes.*copies \(n_envs\)"),
        (lambda: GridWorldEnv(rows=100_000, cols=100_000), r"rows=100000, cols=100000.*bytes.*allowed"),
        (lambda: GridWorldVecEnv(2, rows=100_000, cols=100_000), r"rows=100000, cols=100000"),
        (lambda: GridWorldEnv(rows=1200, cols=1200, render_mode="rgb_array"), r"render_mode='rgb_array'.*bytes"),
        (lambda: GridWorldVecEnv(10_000, rows=20, cols=20, render_mode="rgb_array"), r"render_mode.*10,000 copies"),
    ],
    ids=["grid-n_envs", "blackjack-n_envs", "grid-tables", "vec-grid-tables", "rgb-picture", "rgb-copies"],
)
def test_what_does_not_fit_is_refused_up_front(machine_with_16_gib, make, match):
    start = time.perf_counter()
    with pytest.raises(ValueError, match=match) as error:
        make()
    assert "8.0 GiB: half of the memory available now" in str(error.value)
    assert time.perf_counter() - start < 2.0  # refused before anything large is made (or a MemoryError)


def test_a_model_that_does_not_fit_is_refused_when_asked_for(monkeypatch):
    monkeypatch.setattr(envs.memory, "available_bytes", lambda: 2 * GIB)  # 1 GiB: the tables fit, the model does not
    env = GridWorldEnv(rows=1000, cols=1000)
    vec = GridWorldVecEnv(2, rows=1000, cols=1000)
    for ask in (lambda: env.P, lambda: env.unwrapped.P, lambda: vec.P, lambda: vec.get_attr("P")):
        with pytest.raises(ValueError, match=r"P, the toy-text model of the 1000x1000 grid \(rows=1000.*bytes"):
            ask()
    assert env.reset(seed=0)[0] == 999_000 and vec.reset().tolist() == [999_000] * 2  # the env itself works


def test_small_envs_do_not_read_the_memory(monkeypatch):
    monkeypatch.setattr(envs.memory, "available_bytes", lambda: 0)
    GridWorldEnv(rows=30, cols=30, render_mode="rgb_array").P  # noqa: B018
    GridWorldVecEnv(64, render_mode="rgb_array").render()
    BlackjackVecEnv(1024).reset()


def test_available_memory_is_read_from_the_machine():
    assert 0 < envs.memory.available_bytes() < 2**63 - 1
    assert envs.memory.usable_bytes() == pytest.approx(envs.memory.available_bytes() / 2, rel=0.05)


@pytest.mark.parametrize("action", [4, -1, 1.5, "a", None, (1,)])
def test_invalid_action_raises_value_error(action):
    env = GridWorldEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError):
        env.step(action)


@pytest.mark.parametrize("start", [OBSTACLE, GOOD, BAD, 12, -1, 100, 2.5, "2", [2], (2, 0)])
def test_reset_start_option_invalid(start):
    env = GridWorldEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError):
        env.reset(options={"start": start})


@pytest.mark.parametrize("start", [2.0, np.float64(2.0)], ids=["float", "np.float64"])
def test_reset_start_option_rejects_integral_float(start):
    # The spec says a non-int start index is a ValueError; a float that happens to be integral is
    # still not an int index.
    env = GridWorldEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError):
        env.reset(options={"start": start})


def test_invalid_render_mode_raises():
    with pytest.raises(ValueError):
        GridWorldEnv(render_mode="video")


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"rows": 0}, r"rows"),
        ({"cols": -1}, r"cols"),
        ({"obstacles": [(3, 0)]}, r"obstacle.*outside"),
        ({"obstacles": [(0, 4)]}, r"obstacle.*outside"),
        ({"terminals": {(0, 3): 1.0, (5, 5): -1.0}}, r"terminal.*outside"),
        ({"terminals": {(-1, 0): 1.0}}, r"terminal.*outside"),
        ({"obstacles": [(2, 0)]}, r"start.*obstacle"),
        ({"terminals": {(2, 0): 1.0}}, r"start.*terminal"),
        ({"obstacles": [(1, 1), (0, 3)]}, r"obstacle.*terminal|terminal.*obstacle"),
        ({"transition": np.eye(4) * 0.5}, r"sum"),
        ({"transition": [[1.2, -0.2, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}, r"negative"),
        ({"transition": np.full((3, 4), 0.25)}, r"shape"),
        ({"start": (3, 0)}, r"start.*outside"),
        ({"start": (0, -1)}, r"start.*outside"),
    ],
)
def test_broken_layout_raises_value_error_naming_problem(kwargs, message):
    with pytest.raises(ValueError, match=message):
        GridWorldEnv(**kwargs)


@pytest.mark.parametrize("actions", [np.array([0, 2]), np.array([0.5, 1]), np.array([[0, 1, 1]]), np.array([-1, 0])])
def test_invalid_actions(actions):
    env = BlackjackVecEnv(2, seed=0)
    env.reset()
    with pytest.raises(ValueError):
        env.step(actions)


@pytest.mark.parametrize("n_envs", [0, -1, 2.0, True, "4"])
def test_invalid_n_envs(n_envs):
    with pytest.raises(ValueError, match="n_envs"):
        BlackjackVecEnv(n_envs)


@pytest.mark.parametrize(
    "bad",
    [(3, 5, 0), (22, 5, 0), (11, 5, 1), (13, 0, 1), (13, 11, 0), (21, 10, 2), (13.5, 2, 1), ("13", 2, 1), (13, 2)],
)
def test_invalid_start_states_are_named(bad):
    with pytest.raises(ValueError, match="start state") as error:
        BlackjackVecEnv(2, start_states=[(20, 10, 0), bad])
    assert repr(bad) in str(error.value)
    if all(isinstance(v, int) for v in bad) and len(bad) == 3:
        assert "hard sum 4-21" in str(error.value) and "soft sum 12-21" in str(error.value)


@pytest.mark.parametrize("bad", [[], (13, 2, 1), 13, "13,2,1"])
def test_malformed_start_states(bad):
    with pytest.raises(ValueError, match="start_states"):
        BlackjackVecEnv(2, start_states=bad)
