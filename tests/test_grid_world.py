"""Tests of the scalar grid world `envs.GridWorldEnv` and of its Gymnasium registration.

The default world is the 4x3 world of Russell & Norvig (Artificial Intelligence: A Modern Approach, 3rd ed.,
Figure 17.1):

    0  1  2  3(+1)
    4  #  6  7(-1)
    8  9 10 11          start = 8, obstacle = 5
"""

from __future__ import annotations

import os
import subprocess
import sys
import warnings
from collections import Counter
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils import seeding
from world_facts import BAD, DETERMINISTIC_NEXT, DOWN, EYE, FREE_STATES, GOOD, LEFT, OBSTACLE, RIGHT, START, UP

import envs
from envs import GridWorldEnv

REPO = Path(__file__).resolve().parents[1]

DEFAULT_PICTURE = "- - - *\n- # - *\nO - - -\n"


def reward_of_entering(state: int) -> float:
    return {GOOD: 1.0, BAD: -1.0}.get(state, -0.04)


def next_state_probs(P: dict, s: int, a: int) -> dict[int, float]:
    """P[s][a] summed per next state (two executed moves can bump into the same cell)."""
    probs: Counter = Counter()
    for prob, nxt, _reward, _terminated in P[s][a]:
        probs[nxt] += prob
    return dict(probs)


def chi_square_uniform(counts: Counter, cells: tuple[int, ...]) -> float:
    total = sum(counts.values())
    expected = total / len(cells)
    return sum((counts[c] - expected) ** 2 / expected for c in cells)


def assert_frequencies_match(samples: np.ndarray, probs: dict[int, float], sigmas: float = 4.0) -> None:
    n = samples.size
    observed = Counter(samples.tolist())
    assert set(observed) <= set(probs), f"next states {set(observed) - set(probs)} have probability 0 in P"
    for nxt, p in probs.items():
        sigma = np.sqrt(n * p * (1 - p))
        assert abs(observed[nxt] - n * p) <= sigmas * sigma + 1e-9, (nxt, observed[nxt], n * p)


def sample_next_states(env: GridWorldEnv, state: int, action: int, n: int) -> np.ndarray:
    samples = np.empty(n, dtype=np.int64)
    for i in range(n):
        env.reset(options={"start": state})
        samples[i] = env.step(action)[0]
    return samples


# ----------------------------------------------------------------------------------- spaces, moves
def test_spaces_and_default_start():
    env = GridWorldEnv()
    assert env.observation_space == gym.spaces.Discrete(12)
    assert env.action_space == gym.spaces.Discrete(4)
    obs, info = env.reset(seed=0)
    assert obs == START
    assert isinstance(info, dict)
    assert env.observation_space.contains(obs)


def test_state_index_is_row_times_cols_plus_col():
    env = GridWorldEnv(rows=2, cols=5, obstacles=(), terminals={(0, 4): 1.0}, transition=EYE)
    assert env.observation_space == gym.spaces.Discrete(10)
    obs, _ = env.reset(seed=0)
    assert obs == 1 * 5 + 0  # default start: bottom-left
    assert env.step(RIGHT)[0] == 6
    assert env.step(UP)[0] == 1
    assert env.step(RIGHT)[0] == 2
    env = GridWorldEnv(rows=2, cols=5, obstacles=(), terminals={(0, 4): 1.0}, start=(0, 2), transition=EYE)
    assert env.reset(seed=0)[0] == 2


@pytest.mark.parametrize("state", FREE_STATES)
def test_deterministic_moves(state):
    env = GridWorldEnv(transition=EYE)
    env.reset(seed=0)
    for action in (UP, RIGHT, DOWN, LEFT):
        assert env.reset(options={"start": state})[0] == state
        obs, reward, terminated, truncated, _ = env.step(action)
        expected = DETERMINISTIC_NEXT[state][action]
        assert obs == expected, (state, action)
        assert reward == pytest.approx(reward_of_entering(expected))
        assert terminated is (expected in (GOOD, BAD))
        assert truncated is False


def test_bumps_into_edge_and_obstacle_stay_and_pay_step_reward():
    env = GridWorldEnv(transition=EYE)
    env.reset(seed=0)
    for _ in range(3):  # bottom-left corner: LEFT and DOWN hit the edge
        assert env.step(LEFT)[:3] == (START, pytest.approx(-0.04), False)
        assert env.step(DOWN)[:3] == (START, pytest.approx(-0.04), False)
    env.reset(options={"start": 4})
    assert env.step(RIGHT)[:3] == (4, pytest.approx(-0.04), False)  # obstacle to the right
    env.reset(options={"start": 9})
    assert env.step(UP)[:3] == (9, pytest.approx(-0.04), False)  # obstacle above
    env.reset(options={"start": 6})
    assert env.step(LEFT)[:3] == (6, pytest.approx(-0.04), False)  # obstacle to the left
    env.reset(options={"start": 1})
    assert env.step(DOWN)[:3] == (1, pytest.approx(-0.04), False)  # obstacle below
    env.reset(options={"start": 2})
    assert env.step(UP)[:3] == (2, pytest.approx(-0.04), False)  # top edge


def test_paths_to_both_terminals():
    env = GridWorldEnv(transition=EYE)
    env.reset(seed=0)
    total, visited = 0.0, []
    for action in (UP, UP, RIGHT, RIGHT, RIGHT):
        obs, reward, terminated, truncated, _ = env.step(action)
        visited.append(obs)
        total += reward
    assert visited == [4, 0, 1, 2, GOOD]
    assert reward == 1.0 and terminated and not truncated
    assert total == pytest.approx(1.0 - 4 * 0.04)

    env.reset()
    results = [env.step(a) for a in (RIGHT, RIGHT, UP, RIGHT)]
    assert [r[0] for r in results] == [9, 10, 6, BAD]
    assert [r[2] for r in results] == [False, False, False, True]
    assert results[-1][1] == -1.0


def test_custom_rewards():
    env = GridWorldEnv(terminals={(0, 3): 5.0, (1, 3): -2.0}, step_reward=-0.5, transition=EYE)
    env.reset(seed=0)
    assert env.step(UP)[1] == pytest.approx(-0.5)
    env.reset(options={"start": 2})
    assert env.step(RIGHT)[1:3] == (pytest.approx(5.0), True)
    env.reset(options={"start": 6})
    assert env.step(RIGHT)[1:3] == (pytest.approx(-2.0), True)


def test_numpy_integer_actions_are_accepted():
    env = GridWorldEnv(transition=EYE)
    env.reset(seed=0)
    assert env.step(np.int64(UP))[0] == 4
    assert env.step(np.array(UP))[0] == 0
    assert env.step(np.int32(RIGHT))[0] == 1


# ------------------------------------------------------------------------------------------- model
def test_model_is_toy_text_form_and_sums_to_one():
    P = GridWorldEnv().unwrapped.P
    assert set(P) == set(range(12))
    for s in range(12):
        assert set(P[s]) == {0, 1, 2, 3}
        for a in range(4):
            outcomes = P[s][a]
            assert outcomes, (s, a)
            assert sum(o[0] for o in outcomes) == pytest.approx(1.0)
            for prob, nxt, reward, terminated in outcomes:
                assert 0.0 < prob <= 1.0
                assert 0 <= nxt < 12
                assert isinstance(terminated, bool)
                if s in FREE_STATES:
                    assert nxt != OBSTACLE
                    assert reward == pytest.approx(reward_of_entering(nxt))
                    assert terminated is (nxt in (GOOD, BAD))


def test_model_default_noise_by_hand():
    P = GridWorldEnv().P
    assert next_state_probs(P, START, UP) == pytest.approx({4: 0.8, 9: 0.1, 8: 0.1})
    assert next_state_probs(P, START, RIGHT) == pytest.approx({9: 0.8, 4: 0.1, 8: 0.1})
    assert next_state_probs(P, 6, RIGHT) == pytest.approx({BAD: 0.8, 2: 0.1, 10: 0.1})
    assert next_state_probs(P, 2, RIGHT) == pytest.approx({GOOD: 0.8, 2: 0.1, 6: 0.1})
    assert next_state_probs(P, 0, LEFT) == pytest.approx({0: 0.9, 4: 0.1})
    assert next_state_probs(P, 4, RIGHT) == pytest.approx({4: 0.8, 0: 0.1, 8: 0.1})
    # the opposite move never happens
    assert 0 not in next_state_probs(P, 4, DOWN)


def test_model_with_deterministic_moves_matches_table():
    P = GridWorldEnv(transition=EYE).P
    for s, nexts in DETERMINISTIC_NEXT.items():
        for a, nxt in enumerate(nexts):
            assert P[s][a] == [(1.0, nxt, pytest.approx(reward_of_entering(nxt)), nxt in (GOOD, BAD))]


@pytest.mark.parametrize(("state", "action"), [(START, UP), (6, RIGHT), (2, RIGHT), (0, LEFT), (4, RIGHT), (11, UP)])
def test_step_frequencies_match_model(state, action):
    env = GridWorldEnv()
    env.reset(seed=1000 + 10 * state + action)
    samples = sample_next_states(env, state, action, 20_000)
    assert_frequencies_match(samples, next_state_probs(env.P, state, action))


def test_step_frequencies_match_model_for_skewed_transition():
    # Distinct probabilities for the four executed moves, from the middle of an open 3x3 grid,
    # so every executed move lands in a different cell.
    transition = np.array(
        [
            [0.55, 0.25, 0.15, 0.05],
            [0.05, 0.55, 0.25, 0.15],
            [0.15, 0.05, 0.55, 0.25],
            [0.25, 0.15, 0.05, 0.55],
        ]
    )
    env = GridWorldEnv(rows=3, cols=3, obstacles=(), terminals={(0, 2): 1.0}, transition=transition)
    env.reset(seed=7)
    neighbours = (1, 5, 7, 3)  # UP, RIGHT, DOWN, LEFT of the centre cell 4
    for action in (UP, LEFT):
        probs = next_state_probs(env.P, 4, action)
        assert probs == pytest.approx({neighbours[d]: transition[action, d] for d in range(4)})
        samples = sample_next_states(env, 4, action, 20_000)
        assert_frequencies_match(samples, probs)


# ------------------------------------------------------------------------------------ registration
@pytest.mark.parametrize("env_id", ["GridWorld4x3-v0", "GridWorld-v0"])
def test_registered_with_time_limit_1000(env_id):
    spec = gym.spec(env_id)
    assert spec.max_episode_steps == 1000
    env = gym.make(env_id)
    assert env.spec.max_episode_steps == 1000
    assert isinstance(env.unwrapped, GridWorldEnv)
    assert env.observation_space == gym.spaces.Discrete(12)


@pytest.mark.parametrize("env_id", ["GridWorld4x3-v0", "GridWorld-v0", "envs:GridWorld4x3-v0"])
def test_episode_truncated_at_1000_steps(env_id):
    env = gym.make(env_id, transition=EYE)
    env.reset(seed=0)
    for _ in range(999):
        obs, reward, terminated, truncated, _ = env.step(LEFT)
        assert (obs, terminated, truncated) == (START, False, False)
        assert reward == pytest.approx(-0.04)
    obs, reward, terminated, truncated, _ = env.step(LEFT)
    assert (obs, terminated, truncated) == (START, False, True)


def test_generic_id_takes_layout_kwargs():
    env = gym.make(
        "GridWorld-v0",
        rows=2,
        cols=6,
        obstacles=[(0, 1)],
        terminals=[(0, 5, 2.0)],
        step_reward=-0.1,
        transition=EYE,
    )
    assert env.observation_space == gym.spaces.Discrete(12)
    assert env.reset(seed=0)[0] == 6  # (1, 0)
    assert env.step(UP)[:3] == (0, pytest.approx(-0.1), False)
    assert env.step(RIGHT)[0] == 0  # obstacle at (0, 1)
    env.unwrapped.reset(options={"start": 4})
    assert env.step(RIGHT)[1:3] == (pytest.approx(2.0), True)


def test_import_registers_and_module_prefix_imports_package():
    code = (
        "import sys, gymnasium as gym\n"
        "from gymnasium.envs.registration import registry\n"
        "assert 'GridWorld4x3-v0' not in registry and 'envs' not in sys.modules\n"
        "env = gym.make('envs:GridWorld4x3-v0')\n"
        "assert 'envs' in sys.modules\n"
        "assert 'GridWorld-v0' in registry\n"
        "print(type(env.unwrapped).__name__, env.spec.max_episode_steps, env.reset(seed=0)[0])\n"
    )
    environment = dict(os.environ, PYTHONPATH=str(REPO))
    result = subprocess.run(
        [sys.executable, "-c", code], cwd=REPO, env=environment, capture_output=True, text=True, timeout=120
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.split() == ["GridWorldEnv", "1000", "8"]


def test_import_envs_loads_neither_torch_nor_sb3_and_the_vec_envs_load_them_on_first_use():
    """What a SubprocVecEnv worker imports to know the ids: Gymnasium and numpy, not the agents' stack."""
    code = (
        "import sys, time\n"
        "start = time.perf_counter()\n"
        "import envs\n"
        "seconds = time.perf_counter() - start\n"
        "from gymnasium.envs.registration import registry\n"
        "assert 'GridWorld4x3-v0' in registry and 'GridWorld-v0' in registry\n"
        "heavy = sorted(m for m in ('torch', 'stable_baselines3', 'sb3_mc') if m in sys.modules)\n"
        "from envs import BlackjackVecEnv, GridWorldVecEnv\n"
        "from stable_baselines3.common.vec_env import VecEnv\n"
        "assert issubclass(GridWorldVecEnv, VecEnv) and issubclass(BlackjackVecEnv, VecEnv)\n"
        "assert envs.GridWorldVecEnv is GridWorldVecEnv and 'GridWorldVecEnv' in dir(envs)\n"
        "assert 'sb3_mc' not in sys.modules\n"
        "print(heavy, seconds)\n"
    )
    environment = dict(os.environ, PYTHONPATH=str(REPO))
    result = subprocess.run(
        [sys.executable, "-c", code], cwd=REPO, env=environment, capture_output=True, text=True, timeout=120
    )
    assert result.returncode == 0, result.stderr
    heavy, seconds = result.stdout.rsplit(" ", 1)
    assert heavy == "[]"
    assert float(seconds) < 2.0  # well under 0.5 s on an idle machine; the bound leaves room for a busy one
    with pytest.raises(AttributeError, match="no attribute 'NoSuchEnv'"):
        envs.NoSuchEnv  # noqa: B018


def test_no_module_of_envs_imports_sb3_mc():
    """The env package stands alone: the agents (sb3_mc) import it, never the other way round."""
    import ast

    for path in sorted((REPO / "envs").glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                names = [node.module or ""]
            else:
                continue
            assert not any(name.split(".")[0] == "sb3_mc" for name in names), (path.name, names)


# ------------------------------------------------------------------------------------ model arrays
def test_model_arrays_are_the_model_of_P():
    """`model_arrays()`: continuing outcomes (S, A, K), the rest of the mass ends the episode, and R (S, A)."""
    env = GridWorldEnv(rows=3, cols=5, obstacles=[(1, 1)], terminals={(0, 4): 1.0, (2, 4): -1.0})
    next_states, probs, rewards = env.model_arrays()
    S = env.layout.n_states
    assert env._model is None  # no P was built
    assert np.broadcast_to(next_states, probs.shape).shape == probs.shape == (S, 4, 4) and rewards.shape == (S, 4)
    for s in range(S):
        for a in range(4):
            expected_reward, continuing = 0.0, Counter()
            for prob, nxt, reward, terminated in env.P[s][a]:
                expected_reward += prob * reward
                if not terminated:
                    continuing[nxt] += prob
            got = Counter()
            for k in range(4):
                if probs[s, a, k] > 0:
                    got[int(next_states[s, a, k])] += probs[s, a, k]
            assert got == continuing and rewards[s, a] == expected_reward, (s, a)


def test_model_arrays_are_none_when_P_counts():
    env = GridWorldEnv()
    assert env.model_arrays() is not None
    env.P  # built: from now on P (which a caller may change in place) is the model  # noqa: B018
    assert env.model_arrays() is None
    own = GridWorldEnv()
    own.P = {s: {a: [(1.0, s, 0.0, True)] for a in range(4)} for s in range(12)}
    assert own.model_arrays() is None

    class OwnModel(GridWorldEnv):
        @property
        def P(self) -> dict:
            return {s: {a: [(1.0, s, 0.0, True)] for a in range(4)} for s in range(12)}

    assert OwnModel().model_arrays() is None


def test_vec_env_and_its_copies_give_the_arrays_of_the_world_they_share():
    kwargs = {"rows": 4, "cols": 6, "terminals": {(0, 5): 1.0}}
    vec = envs.GridWorldVecEnv(3, **kwargs)
    expected = GridWorldEnv(**kwargs).model_arrays()
    for arrays in (vec.model_arrays(), vec.env_method("model_arrays", indices=[2])[0]):
        for got, want in zip(arrays, expected, strict=True):
            np.testing.assert_array_equal(got, want)
    vec.P  # noqa: B018
    assert vec.model_arrays() is None  # the shared env's P was built: P counts


# -------------------------------------------------------------------------------- exploring starts
def test_without_exploring_starts_every_reset_is_the_start():
    env = GridWorldEnv()
    env.reset(seed=3)
    assert {env.reset()[0] for _ in range(200)} == {START}


def test_exploring_starts_are_uniform_over_free_cells():
    env = GridWorldEnv(exploring_starts=True)
    env.reset(seed=11)
    counts = Counter(env.reset()[0] for _ in range(9_000))
    assert set(counts) == set(FREE_STATES)
    # 8 degrees of freedom: P(chi2 > 30) is about 2e-4
    assert chi_square_uniform(counts, FREE_STATES) < 30.0


def test_exploring_starts_in_other_layout_skip_obstacles_and_terminals():
    env = GridWorldEnv(rows=3, cols=3, obstacles=[(1, 1)], terminals={(0, 2): 1.0}, exploring_starts=True)
    env.reset(seed=5)
    counts = Counter(env.reset()[0] for _ in range(3_500))
    cells = (0, 1, 3, 5, 6, 7, 8)
    assert set(counts) == set(cells)
    assert chi_square_uniform(counts, cells) < 27.0  # 6 dof


@pytest.mark.parametrize("exploring_starts", [False, True])
def test_reset_start_option(exploring_starts):
    env = GridWorldEnv(exploring_starts=exploring_starts, transition=EYE)
    env.reset(seed=0)
    for state in FREE_STATES:
        for _ in range(3):
            assert env.reset(options={"start": state})[0] == state
        assert env.step(RIGHT)[0] == DETERMINISTIC_NEXT[state][RIGHT]  # it really is there
    assert env.reset(options={"start": np.int64(2)})[0] == 2


# ------------------------------------------------------------------------------------------ render
def test_render_ansi_exact_picture():
    env = GridWorldEnv(render_mode="ansi", transition=EYE)
    env.reset(seed=0)
    assert env.render() == DEFAULT_PICTURE
    env.step(UP)
    assert env.render() == "- - - *\nO # - *\n- - - -\n"
    env.step(UP)
    env.step(RIGHT)
    assert env.render() == "- O - *\n- # - *\n- - - -\n"


def test_render_human_prints_picture(capsys):
    env = GridWorldEnv(render_mode="human", transition=EYE)
    capsys.readouterr()
    env.reset(seed=0)
    assert DEFAULT_PICTURE in capsys.readouterr().out
    result = env.step(RIGHT)
    assert "- - - *\n- # - *\n- O - -\n" in capsys.readouterr().out
    assert result[0] == 9
    assert env.render() is None
    assert "- O - -" in capsys.readouterr().out


def test_render_rgb_array():
    env = GridWorldEnv(render_mode="rgb_array", transition=EYE)
    env.reset(seed=0)
    image = env.render()
    assert isinstance(image, np.ndarray)
    assert image.ndim == 3 and image.shape[2] == 3 and image.dtype == np.uint8
    assert image.shape[0] > 0 and image.shape[1] > 0
    assert np.array_equal(env.render(), image)
    env.step(UP)
    moved = env.render()
    assert moved.shape == image.shape
    assert not np.array_equal(moved, image)  # the robot is drawn somewhere else


# ------------------------------------------------------------------------------------ env checkers
def test_gymnasium_env_checker_passes_without_warnings():
    from gymnasium.utils.env_checker import check_env

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(gym.make("GridWorld4x3-v0").unwrapped)
        check_env(gym.make("GridWorld4x3-v0", exploring_starts=True).unwrapped)


def test_sb3_env_checker_passes_without_warnings():
    from stable_baselines3.common.env_checker import check_env

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(envs.GridWorldEnv())
        check_env(envs.GridWorldEnv(exploring_starts=True, render_mode="ansi"))


# ---------------------------------------------------------------------------------- broken layouts


@pytest.mark.parametrize("env_id", ["GridWorld-v0", "GridWorld4x3-v0"])
def test_broken_layout_through_make(env_id):
    with pytest.raises(ValueError, match=r"obstacle.*outside"):
        gym.make(env_id, obstacles=[(9, 9)])


# ----------------------------------------------------------------------------------------- seeding
def rollout(env: GridWorldEnv, seed: int | None, n_steps: int = 300) -> list:
    action_rng = np.random.default_rng(123)
    obs, _ = env.reset(seed=seed)
    trajectory = [obs]
    for _ in range(n_steps):
        obs, reward, terminated, truncated, _ = env.step(int(action_rng.integers(4)))
        trajectory.append((obs, reward, terminated))
        if terminated or truncated:
            trajectory.append(env.reset()[0])
    return trajectory


@pytest.mark.parametrize("exploring_starts", [False, True])
def test_same_seed_same_trajectory(exploring_starts):
    first = rollout(GridWorldEnv(exploring_starts=exploring_starts), seed=42)
    second = rollout(GridWorldEnv(exploring_starts=exploring_starts), seed=42)
    assert first == second
    env = GridWorldEnv(exploring_starts=exploring_starts)
    rollout(env, seed=1)
    assert rollout(env, seed=42) == first  # reseeding an used env restarts the stream
    assert rollout(GridWorldEnv(exploring_starts=exploring_starts), seed=43) != first


def test_np_random_comes_from_gymnasium_seeding():
    env = GridWorldEnv()
    env.reset(seed=2024)
    expected, _ = seeding.np_random(2024)
    assert env.np_random.bit_generator.state == expected.bit_generator.state
    assert env.np_random_seed == 2024
