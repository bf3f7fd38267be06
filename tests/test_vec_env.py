"""Tests of the native vectorized grid world `envs.GridWorldVecEnv` (an SB3 VecEnv).

The default world is the 4x3 world of Russell & Norvig (Artificial Intelligence: A Modern Approach, 3rd ed.,
Figure 17.1):

    0  1  2  3(+1)
    4  #  6  7(-1)
    8  9 10 11          start = 8, obstacle = 5
"""

from __future__ import annotations

import copy
import pickle
import warnings
from collections import Counter

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import VecEnv, VecMonitor, VecNormalize
from world_facts import BAD, DETERMINISTIC_NEXT, DOWN, EYE, FREE_STATES, GOOD, LEFT, RIGHT, START, UP

from envs import GridWorldEnv, GridWorldVecEnv

RUNNING = {"TimeLimit.truncated": False}


def reward_of_entering(state: int) -> float:
    return {GOOD: 1.0, BAD: -1.0}.get(state, -0.04)


def next_state_probs(P: dict, s: int, a: int) -> dict[int, float]:
    probs: Counter = Counter()
    for prob, nxt, _reward, _terminated in P[s][a]:
        probs[nxt] += prob
    return dict(probs)


def landed(obs: np.ndarray, dones: np.ndarray, infos: list[dict]) -> np.ndarray:
    """The states the envs moved into (the terminal observation for envs that were reset)."""
    result = obs.copy()
    for i in np.flatnonzero(dones):
        result[i] = infos[i]["terminal_observation"]
    return result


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


def ks_statistic(a: np.ndarray, b: np.ndarray) -> float:
    """Two-sample Kolmogorov-Smirnov statistic sup |F_a - F_b|."""
    grid = np.union1d(a, b)
    cdf_a = np.searchsorted(np.sort(a), grid, side="right") / a.size
    cdf_b = np.searchsorted(np.sort(b), grid, side="right") / b.size
    return float(np.max(np.abs(cdf_a - cdf_b)))


class ConstantModel:
    """Just enough of an SB3 model for `evaluate_policy`: always the same action (integers, as SB3's models give)."""

    def __init__(self, n_envs: int, action: int) -> None:
        self.n_envs, self.action = n_envs, action

    def predict(self, observation, state=None, episode_start=None, deterministic=False):
        return np.full(self.n_envs, self.action), None


# ------------------------------------------------------------------------------- shapes and types
def test_is_a_vec_env_with_world_spaces():
    env = GridWorldVecEnv(5)
    assert isinstance(env, VecEnv)
    assert env.num_envs == 5
    assert env.observation_space == gym.spaces.Discrete(12)
    assert env.action_space == gym.spaces.Discrete(4)


def test_reset_and_step_shapes_and_dtypes():
    env = GridWorldVecEnv(5, seed=0)
    obs = env.reset()
    assert isinstance(obs, np.ndarray) and obs.shape == (5,)
    assert np.issubdtype(obs.dtype, np.integer)
    assert obs.tolist() == [START] * 5
    obs, rewards, dones, infos = env.step(np.array([0, 1, 2, 3, 0]))
    assert obs.shape == (5,) and np.issubdtype(obs.dtype, np.integer)
    assert rewards.shape == (5,) and rewards.dtype == np.float32
    assert dones.shape == (5,) and dones.dtype == np.bool_
    assert isinstance(infos, list) and len(infos) == 5
    assert all(env.observation_space.contains(int(o)) for o in obs)


def test_deterministic_moves_match_table():
    pairs = [(s, a) for s in FREE_STATES for a in range(4)]
    env = GridWorldVecEnv(len(pairs), seed=0, transition=EYE)
    env.set_options([{"start": s} for s, _ in pairs])
    assert env.reset().tolist() == [s for s, _ in pairs]
    obs, rewards, dones, infos = env.step(np.array([a for _, a in pairs]))
    moved = landed(obs, dones, infos)
    for i, (s, a) in enumerate(pairs):
        expected = DETERMINISTIC_NEXT[s][a]
        assert moved[i] == expected, (s, a)
        assert rewards[i] == pytest.approx(reward_of_entering(expected))
        assert bool(dones[i]) is (expected in (GOOD, BAD))
        if dones[i]:
            assert obs[i] == START  # auto-reset to the start
            assert infos[i]["TimeLimit.truncated"] is False


def test_terminal_info_and_auto_reset():
    env = GridWorldVecEnv(3, seed=0, transition=EYE)
    env.set_options([{"start": 2}, {"start": 6}, {}])
    env.reset()
    obs, rewards, dones, infos = env.step(np.array([RIGHT, RIGHT, RIGHT]))
    assert dones.tolist() == [True, True, False]
    assert rewards.tolist() == pytest.approx([1.0, -1.0, -0.04])
    assert obs.tolist() == [START, START, 9]
    assert infos[0]["terminal_observation"] == GOOD
    assert infos[1]["terminal_observation"] == BAD
    for info, ret in ((infos[0], 1.0), (infos[1], -1.0)):
        assert info["TimeLimit.truncated"] is False
        assert info["episode"]["r"] == pytest.approx(ret)
        assert info["episode"]["l"] == 1
        assert info["episode"]["t"] >= 0.0
    assert "terminal_observation" not in infos[2] and "episode" not in infos[2]
    assert infos[2] == RUNNING
    # the start options applied only to the explicit reset: auto-reset went to the default start
    obs, *_ = env.step(np.array([UP, UP, UP]))
    assert obs.tolist() == [4, 4, 9]  # env 2 bumped into the obstacle above 9


def test_episode_info_matches_summed_rewards_and_lengths():
    n = 16
    env = GridWorldVecEnv(n, seed=3)
    env.reset()
    rng = np.random.default_rng(4)
    returns, lengths = np.zeros(n), np.zeros(n, dtype=int)
    finished = 0
    for _ in range(400):
        obs, rewards, dones, infos = env.step(rng.integers(0, 4, size=n))
        returns += rewards
        lengths += 1
        for i in range(n):
            if dones[i]:
                finished += 1
                assert infos[i]["episode"]["l"] == lengths[i]
                assert infos[i]["episode"]["r"] == pytest.approx(returns[i], abs=1e-4)
                assert infos[i]["terminal_observation"] in (GOOD, BAD)
                assert obs[i] == START
                returns[i], lengths[i] = 0.0, 0
            else:
                assert infos[i] == RUNNING
    assert finished > 50


# ----------------------------------------------------------------------------- shared running info
def running_info() -> dict:
    env = GridWorldVecEnv(2, seed=0, transition=EYE)
    env.reset()
    *_, infos = env.step(np.array([LEFT, LEFT]))
    return infos[0]


def test_running_info_is_shared_and_read_only():
    env = GridWorldVecEnv(3, seed=0, transition=EYE)
    env.reset()
    *_, infos = env.step(np.array([LEFT, LEFT, LEFT]))
    info = infos[0]
    assert info == RUNNING
    assert infos[1] is info and infos[2] is info
    with pytest.raises(TypeError):
        info["x"] = 1
    with pytest.raises(TypeError):
        info["TimeLimit.truncated"] = True
    with pytest.raises(TypeError):
        del info["TimeLimit.truncated"]
    with pytest.raises(TypeError):
        info.update(x=1)
    with pytest.raises(TypeError):
        info.setdefault("x", 1)
    with pytest.raises(TypeError):
        info.pop("TimeLimit.truncated")
    with pytest.raises(TypeError):
        info.popitem()
    with pytest.raises(TypeError):
        info.clear()
    assert info == RUNNING
    assert running_info() == RUNNING


def test_running_info_in_place_or_raises():
    info = running_info()
    try:
        with pytest.raises(TypeError):
            info |= {"x": 1}
    finally:
        if "x" in info:  # undo the leak so that the other tests see a clean shared dict
            dict.__delitem__(info, "x")


def test_copies_of_running_info_are_plain_dicts():
    info = running_info()
    copies = (dict(info), info.copy(), copy.copy(info), copy.deepcopy(info), pickle.loads(pickle.dumps(info)))
    for made in copies:
        assert type(made) is dict
        assert made == RUNNING
        made["x"] = 1  # writable
        assert made["x"] == 1
    assert info == RUNNING


# ------------------------------------------------------------------------------------- time limit
def test_truncated_at_exactly_1000_steps():
    env = GridWorldVecEnv(3, seed=0, transition=EYE)
    env.reset()
    left = np.full(3, LEFT)
    for _ in range(999):
        obs, rewards, dones, infos = env.step(left)
        assert not dones.any()
        assert infos[0]["TimeLimit.truncated"] is False
    obs, rewards, dones, infos = env.step(left)
    assert dones.tolist() == [True] * 3
    for info in infos:
        assert info["TimeLimit.truncated"] is True
        assert info["terminal_observation"] == START
        assert info["episode"]["l"] == 1000
        assert info["episode"]["r"] == pytest.approx(-40.0, abs=1e-3)
    assert obs.tolist() == [START] * 3
    for _ in range(999):  # the counter restarted with the new episode
        assert not env.step(left)[2].any()
    assert env.step(left)[2].all()


def test_custom_time_limit_and_mixed_finishes():
    env = GridWorldVecEnv(2, seed=0, max_episode_steps=3, transition=EYE)
    env.set_options([{"start": 1}, {}])
    env.reset()
    dones_seen = []
    for action in ([RIGHT, LEFT], [RIGHT, LEFT], [LEFT, LEFT]):
        obs, rewards, dones, infos = env.step(np.array(action))
        dones_seen.append(dones.tolist())
    # env 0: 1 -> 2 -> 3 terminates at step 2; env 1 bumps and is cut at step 3
    assert dones_seen == [[False, False], [True, False], [False, True]]
    assert infos[1]["TimeLimit.truncated"] is True and infos[1]["episode"]["l"] == 3


def test_terminal_on_last_step_is_not_truncated():
    env = GridWorldVecEnv(1, seed=0, max_episode_steps=1, transition=EYE)
    env.set_options({"start": 2})
    env.reset()
    _, _, dones, infos = env.step(np.array([RIGHT]))
    assert dones[0] and infos[0]["terminal_observation"] == GOOD
    assert infos[0]["TimeLimit.truncated"] is False


def test_no_time_limit_never_truncates():
    env = GridWorldVecEnv(2, seed=0, max_episode_steps=None, transition=EYE)
    env.reset()
    left = np.full(2, LEFT)
    for _ in range(2500):
        obs, rewards, dones, infos = env.step(left)
        assert not dones.any()
    assert infos[0] == RUNNING
    assert obs.tolist() == [START, START]


# ------------------------------------------------------------------------------- starts and seeds
def test_without_exploring_starts_resets_go_to_start():
    env = GridWorldVecEnv(200, seed=1)
    assert set(env.reset().tolist()) == {START}
    rng = np.random.default_rng(2)
    restarts = []
    for _ in range(100):
        obs, _, dones, _ = env.step(rng.integers(0, 4, size=200))
        restarts.extend(obs[dones].tolist())
    assert len(restarts) > 100
    assert set(restarts) == {START}


def test_exploring_starts_uniform_at_reset():
    env = GridWorldVecEnv(9_000, seed=5, exploring_starts=True)
    counts = Counter(env.reset().tolist())
    assert set(counts) == set(FREE_STATES)
    assert chi_square_uniform(counts, FREE_STATES) < 30.0  # 8 dof, P(> 30) about 2e-4
    second = env.reset()
    assert set(second.tolist()) == set(FREE_STATES)


def test_exploring_starts_uniform_at_auto_reset():
    n = 1_000
    env = GridWorldVecEnv(n, seed=6, exploring_starts=True)
    env.reset()
    rng = np.random.default_rng(7)
    restarts: list[int] = []
    while len(restarts) < 9_000:
        obs, _, dones, _ = env.step(rng.integers(0, 4, size=n))
        restarts.extend(obs[dones].tolist())
    counts = Counter(restarts)
    assert set(counts) == set(FREE_STATES)
    assert chi_square_uniform(counts, FREE_STATES) < 30.0


def test_exploring_starts_in_other_layout():
    env = GridWorldVecEnv(
        3_500, seed=8, rows=3, cols=3, obstacles=[(1, 1)], terminals={(0, 2): 1.0}, exploring_starts=True
    )
    cells = (0, 1, 3, 5, 6, 7, 8)
    counts = Counter(env.reset().tolist())
    assert set(counts) == set(cells)
    assert chi_square_uniform(counts, cells) < 27.0  # 6 dof


def run(env: GridWorldVecEnv, n_steps: int = 200, action_seed: int = 0) -> list[tuple]:
    rng = np.random.default_rng(action_seed)
    record = [tuple(env.reset().tolist())]
    for _ in range(n_steps):
        obs, rewards, dones, _ = env.step(rng.integers(0, 4, size=env.num_envs))
        record.append((tuple(obs.tolist()), tuple(rewards.tolist()), tuple(dones.tolist())))
    return record


def test_same_seed_same_trajectories():
    first = run(GridWorldVecEnv(8, seed=123, exploring_starts=True))
    second = run(GridWorldVecEnv(8, seed=123, exploring_starts=True))
    assert first == second
    assert run(GridWorldVecEnv(8, seed=124, exploring_starts=True)) != first


def test_seed_then_reset_restarts_stream():
    env = GridWorldVecEnv(8, exploring_starts=True)
    env.seed(77)
    first = run(env)
    run(env, action_seed=5)  # move the generator on
    env.seed(77)
    assert run(env) == first
    other = GridWorldVecEnv(8, seed=1, exploring_starts=True)
    run(other)
    other.seed(77)
    assert run(other) == first
    env.seed(78)
    assert run(env) != first


def test_set_options_start():
    env = GridWorldVecEnv(4, seed=0, transition=EYE)
    env.set_options({"start": 2})
    assert env.reset().tolist() == [2, 2, 2, 2]
    assert env.step(np.full(4, DOWN))[0].tolist() == [6, 6, 6, 6]  # really in cell 2
    assert env.reset().tolist() == [START] * 4  # options are used by one reset only
    env.set_options([{"start": 0}, {}, {"start": 11}, {"start": 4}])
    assert env.reset().tolist() == [0, START, 11, 4]


def test_set_options_start_with_exploring_starts():
    env = GridWorldVecEnv(50, seed=0, exploring_starts=True)
    env.set_options({"start": 10})
    assert set(env.reset().tolist()) == {10}


# --------------------------------------------------------------------- statistics vs scalar env
@pytest.mark.parametrize(("state", "action"), [(START, UP), (6, RIGHT), (2, RIGHT), (0, LEFT), (4, RIGHT)])
def test_transition_frequencies_match_model(state, action):
    n = 20_000
    env = GridWorldVecEnv(n, seed=100 + 10 * state + action)
    env.set_options({"start": state})
    env.reset()
    obs, _, dones, infos = env.step(np.full(n, action))
    assert_frequencies_match(landed(obs, dones, infos), next_state_probs(env.P, state, action))


def test_transition_frequencies_match_model_for_skewed_transition():
    transition = np.array(
        [
            [0.55, 0.25, 0.15, 0.05],
            [0.05, 0.55, 0.25, 0.15],
            [0.15, 0.05, 0.55, 0.25],
            [0.25, 0.15, 0.05, 0.55],
        ]
    )
    n = 20_000
    env = GridWorldVecEnv(n, seed=9, rows=3, cols=3, obstacles=(), terminals={(0, 2): 1.0}, transition=transition)
    neighbours = (1, 5, 7, 3)  # UP, RIGHT, DOWN, LEFT of the centre cell 4
    for action in range(4):
        env.set_options({"start": 4})
        env.reset()
        obs, _, dones, infos = env.step(np.full(n, action))
        probs = next_state_probs(env.P, 4, action)
        assert probs == pytest.approx({neighbours[d]: transition[action, d] for d in range(4)})
        assert_frequencies_match(landed(obs, dones, infos), probs)


def scalar_episode_lengths(n_episodes: int, seed: int) -> np.ndarray:
    env = GridWorldEnv()
    env.reset(seed=seed)
    rng = np.random.default_rng(seed + 1)
    lengths = np.empty(n_episodes, dtype=np.int64)
    for k in range(n_episodes):
        env.reset()
        steps, terminated = 0, False
        while not terminated:
            _, _, terminated, _, _ = env.step(int(rng.integers(4)))
            steps += 1
        lengths[k] = steps
    return lengths


def vec_episode_lengths(n_episodes: int, seed: int) -> np.ndarray:
    """The first episode of each of n_episodes envs (no bias towards short episodes)."""
    env = GridWorldVecEnv(n_episodes, seed=seed)
    env.reset()
    rng = np.random.default_rng(seed + 1)
    lengths = np.zeros(n_episodes, dtype=np.int64)
    while (lengths == 0).any():
        _, _, dones, infos = env.step(rng.integers(0, 4, size=n_episodes))
        for i in np.flatnonzero(dones & (lengths == 0)):
            lengths[i] = infos[i]["episode"]["l"]
    return lengths


def test_random_policy_episode_lengths_match_scalar_env():
    n = 3_000
    scalar = scalar_episode_lengths(n, seed=20)
    vec = vec_episode_lengths(n, seed=21)
    standard_error = np.sqrt(scalar.var(ddof=1) / n + vec.var(ddof=1) / n)
    assert abs(scalar.mean() - vec.mean()) < 4 * standard_error
    # two-sample KS at alpha = 0.001: c = sqrt(-ln(alpha / 2) / 2) ~ 1.95 (conservative for integers)
    assert ks_statistic(scalar, vec) < 1.95 * np.sqrt(2 / n)
    # and both are close to a sensible figure: random walks of a few dozen steps
    assert 15 < vec.mean() < 60


# --------------------------------------------------------------------------------- SB3 integration
def test_model_attribute_is_the_scalar_envs():
    assert GridWorldVecEnv(2).P == GridWorldEnv().P
    kwargs = {"rows": 2, "cols": 5, "obstacles": [(0, 1)], "terminals": {(0, 4): 2.0}, "step_reward": -0.1}
    assert GridWorldVecEnv(2, **kwargs).P == GridWorldEnv(**kwargs).P
    assert GridWorldVecEnv(2, **kwargs).P != GridWorldEnv().P


def test_vec_monitor_wraps():
    env = VecMonitor(GridWorldVecEnv(4, seed=0))
    env.reset()
    rng = np.random.default_rng(0)
    episodes = []
    for _ in range(300):
        _, rewards, dones, infos = env.step(rng.integers(0, 4, size=4))
        assert rewards.shape == (4,)
        episodes.extend(infos[i]["episode"] for i in np.flatnonzero(dones))
    assert len(episodes) > 10
    assert all(e["l"] >= 1 for e in episodes)


def test_vec_normalize_wraps():
    # SB3 normalises only Box/Dict observations, so a Discrete world is wrapped with norm_obs=False
    env = VecNormalize(GridWorldVecEnv(4, seed=0), norm_obs=False, norm_reward=True, gamma=0.99)
    obs = env.reset()
    assert obs.tolist() == [START] * 4
    rng = np.random.default_rng(0)
    for _ in range(50):
        obs, rewards, dones, infos = env.step(rng.integers(0, 4, size=4))
        assert np.all(np.isfinite(rewards))
    assert env.get_original_reward().shape == (4,)


def test_evaluate_policy_with_trivial_model():
    env = GridWorldVecEnv(3, seed=0, transition=EYE, start=(0, 0))
    model = ConstantModel(3, RIGHT)  # 0 -> 1 -> 2 -> +1
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no "not wrapped with a Monitor" warning: it reports episodes itself
        rewards, lengths = evaluate_policy(model, env, n_eval_episodes=6, return_episode_rewards=True)
    assert rewards == pytest.approx([0.92] * 6)
    assert lengths == [3] * 6
    mean, std = evaluate_policy(ConstantModel(3, RIGHT), VecMonitor(env), n_eval_episodes=6)
    assert mean == pytest.approx(0.92) and std == pytest.approx(0.0, abs=1e-6)


def test_evaluate_policy_default_world():
    env = VecMonitor(GridWorldVecEnv(4, seed=0))
    mean, std = evaluate_policy(ConstantModel(4, RIGHT), env, n_eval_episodes=20)
    assert -1.0 - 0.04 * 1000 <= mean <= 1.0
    assert np.isfinite(std)


def test_get_attr_env_method_env_is_wrapped():
    env = GridWorldVecEnv(3)
    assert env.get_attr("render_mode") == [None, None, None]
    assert GridWorldVecEnv(2, render_mode="rgb_array").get_attr("render_mode") == ["rgb_array"] * 2
    assert env.get_attr("nrow", indices=[0, 2]) == [3, 3]
    assert env.env_method("get_wrapper_attr", "ncol") == [4, 4, 4]
    assert env.env_method("get_wrapper_attr", "ncol", indices=1) == [4]
    # the copies report Monitor's episode statistics themselves, which is what SB3's evaluation checks for
    assert env.env_is_wrapped(Monitor) == [True, True, True]
    assert env.env_is_wrapped(gym.Wrapper, indices=[1]) == [False]


def test_rgb_array_images():
    env = GridWorldVecEnv(3, seed=0, render_mode="rgb_array", transition=EYE)
    env.reset()
    env.step(np.array([UP, RIGHT, LEFT]))
    images = env.get_images()
    assert len(images) == 3
    for image in images:
        assert image.ndim == 3 and image.shape[2] == 3 and image.dtype == np.uint8
    scalar = GridWorldEnv(render_mode="rgb_array", transition=EYE)
    for image, action in zip(images, (UP, RIGHT, LEFT), strict=True):
        scalar.reset(seed=0)
        scalar.step(action)
        assert np.array_equal(image, scalar.render())
    tiled = env.render()
    assert isinstance(tiled, np.ndarray) and tiled.ndim == 3 and tiled.dtype == np.uint8


def test_column_and_numpy_integer_actions_are_accepted_floats_are_not():
    env = GridWorldVecEnv(3, seed=0, transition=EYE)
    env.reset()
    assert env.step(np.ones(3, dtype=np.uint8))[0].tolist() == [9, 9, 9]
    assert env.step(np.array([[0], [1], [3]]))[0].tolist() == [9, 10, 8]
    with pytest.raises(ValueError, match="integer dtype"):  # as the scalar env refuses 1.0, so does the VecEnv
        env.step(np.ones(3))
