"""Tests of `envs.blackjack_vec_env.BlackjackVecEnv`, Blackjack-v1's rules (natural=False, sab=False) in numpy.

The reference for conventions is a DummyVecEnv of `Monitor(gym.make("Blackjack-v1", sab=False))` (Gymnasium 1.4
registers Blackjack-v1 with sab=True); the reference for the game is the exact model `sb3_mc.blackjack_model`.
"""

from __future__ import annotations

import warnings
from collections import Counter

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, VecCheckNan, VecEnv, VecMonitor

from envs.blackjack_vec_env import BlackjackVecEnv
from sb3_mc import ExploringStarts, dp
from sb3_mc import blackjack_model as bm

RUNNING = {"TimeLimit.truncated": False}
STICK, HIT = bm.STICK, bm.HIT
FIG_5_3_STATE = (13, 2, 1)
EXAMPLE_5_3 = [(t, c, a) for t in range(12, 22) for c in range(1, 11) for a in (0, 1)]


def states_of(obs: tuple) -> np.ndarray:
    return np.array([bm.state_index(*o) for o in zip(*(p.tolist() for p in obs), strict=True)])


def landed(obs: tuple, dones: np.ndarray, infos: list[dict]) -> np.ndarray:
    """State indices the tables moved into (the terminal observation for tables that dealt again)."""
    result = states_of(obs)
    for i in np.flatnonzero(dones):
        result[i] = bm.state_index(*infos[i]["terminal_observation"])
    return result


def assert_frequencies_match(observed: Counter, probs: dict, n: int, sigmas: float = 4.5) -> None:
    assert set(observed) <= set(probs), f"outcomes {set(observed) - set(probs)} have probability 0 in the model"
    for key, p in probs.items():
        sigma = np.sqrt(n * p * (1 - p))
        assert abs(observed[key] - n * p) <= sigmas * sigma + 1e-9, (key, observed[key], n * p)


def assert_chi_square_ok(observed: Counter, probs: dict, n: int) -> None:
    chi2 = sum((observed[k] - n * p) ** 2 / (n * p) for k, p in probs.items())
    dof = len(probs) - 1
    assert chi2 < dof + 6 * np.sqrt(2 * dof), (chi2, dof)  # mean dof, sd sqrt(2 dof)


class TablePolicy:
    """Just enough of an SB3 model for `evaluate_policy`: a fixed action per state index."""

    def __init__(self, policy: np.ndarray) -> None:
        self.policy = policy

    def predict(self, observation, state=None, episode_start=None, deterministic=False):
        return self.policy[states_of(observation)], None


def play(env: BlackjackVecEnv, policy: np.ndarray, hands: int) -> np.ndarray:
    """Final rewards of the first `hands` hands finished under a deterministic policy."""
    obs = env.reset()
    rewards: list[np.ndarray] = []
    done_hands = 0
    while done_hands < hands:
        obs, reward, dones, _ = env.step(policy[states_of(obs)])
        rewards.append(reward[dones])
        done_hands += int(dones.sum())
    return np.concatenate(rewards)[:hands]


# ------------------------------------------------------------------------------ conventions
def test_spaces_and_types_are_dummy_vec_envs():
    real = DummyVecEnv([lambda: Monitor(gym.make("Blackjack-v1", sab=False))] * 3)
    env = BlackjackVecEnv(3, seed=0)
    assert isinstance(env, VecEnv) and env.num_envs == 3
    assert env.observation_space == real.observation_space and env.action_space == real.action_space
    for vec in (real, env):
        vec.seed(0)
        obs = vec.reset()
        assert isinstance(obs, tuple) and len(obs) == 3
        assert all(isinstance(p, np.ndarray) and p.dtype == np.int64 and p.shape == (3,) for p in obs)
        assert vec.reset_infos == [{}, {}, {}]
        obs, rewards, dones, infos = vec.step(np.array([STICK, STICK, STICK]))
        assert all(isinstance(p, np.ndarray) and p.dtype == np.int64 and p.shape == (3,) for p in obs)
        assert rewards.dtype == np.float32 and rewards.shape == (3,)
        assert dones.dtype == np.bool_ and dones.tolist() == [True] * 3
        for info in infos:
            assert set(info) == {"TimeLimit.truncated", "terminal_observation", "episode"}
            assert info["TimeLimit.truncated"] is False
            last = info["terminal_observation"]
            assert type(last) is tuple and [type(v) for v in last] == [int, int, int]
            assert set(info["episode"]) == {"r", "l", "t"} and info["episode"]["l"] == 1
            assert type(info["episode"]["r"]) is float and type(info["episode"]["l"]) is int


def test_stick_ends_with_the_observation_and_deals_again():
    env = BlackjackVecEnv(500, seed=1)
    before = env.reset()
    obs, rewards, dones, infos = env.step(np.zeros(500, dtype=int))
    assert dones.all()
    for i, info in enumerate(infos):
        assert info["terminal_observation"] == tuple(int(p[i]) for p in before)  # sticking changes nothing
        assert info["episode"]["r"] == rewards[i] and info["episode"]["l"] == 1
    assert set(rewards.tolist()) == {-1.0, 0.0, 1.0}
    assert not all(np.array_equal(a, b) for a, b in zip(obs, before, strict=True))  # new hands


def test_episode_infos_count_steps_and_returns_exactly():
    n = 64
    env = BlackjackVecEnv(n, seed=2)
    obs = env.reset()
    rng = np.random.default_rng(3)
    P = bm.blackjack_model()
    lengths, returns = np.zeros(n, dtype=int), np.zeros(n)
    finished = 0
    for _ in range(300):
        actions = (rng.random(n) < 0.7).astype(int)  # mostly hit: longer hands
        before = states_of(obs)
        obs, rewards, dones, infos = env.step(actions)
        lengths += 1
        returns += rewards
        after = landed(obs, dones, infos)
        for i in range(n):
            # every step is one the model allows, with its reward and termination
            allowed = {(nxt, r, t) for p, nxt, r, t in P[before[i]][actions[i]] if p > 0}
            assert (after[i], float(rewards[i]), bool(dones[i])) in allowed
            if dones[i]:
                finished += 1
                assert infos[i]["episode"]["l"] == lengths[i]
                assert infos[i]["episode"]["r"] == returns[i]
                lengths[i], returns[i] = 0, 0.0
            else:
                assert infos[i] == RUNNING and rewards[i] == 0.0
    assert finished > 3_000


def test_vec_monitor_and_check_nan_wrap():
    with pytest.warns(UserWarning, match="already wrapped with a `Monitor`"):  # true: it reports episodes itself
        monitored = VecMonitor(BlackjackVecEnv(4, seed=0))
    env = VecCheckNan(monitored, raise_exception=True)
    env.reset()
    episodes = []
    for _ in range(50):
        _, rewards, dones, infos = env.step(np.ones(4, dtype=int))
        episodes.extend((infos[i]["episode"]["r"], rewards[i]) for i in np.flatnonzero(dones))
    assert len(episodes) > 20 and all(r == reward == -1.0 for r, reward in episodes)  # always hitting busts


def test_its_spaces_and_every_observation_pass_what_sb3s_env_checker_checks():
    # SB3's check_env takes a single gym.Env, and a VecEnv's copies cannot be stepped one by one, so its checks of
    # the spaces and of each observation are made here on every table: spaces of gymnasium, no goal-conditioned
    # env, and each table's observation from reset and step (and each terminal observation) a tuple in the space.
    env = BlackjackVecEnv(8, seed=0)
    space = env.observation_space
    assert isinstance(space, gym.spaces.Space) and isinstance(env.action_space, gym.spaces.Space)
    assert space == gym.spaces.Tuple((gym.spaces.Discrete(32), gym.spaces.Discrete(11), gym.spaces.Discrete(2)))
    assert env.action_space == gym.spaces.Discrete(2) and not hasattr(env, "compute_reward")
    obs = env.reset()
    ends = 0
    for _ in range(5):
        assert isinstance(obs, tuple) and len(obs) == 3
        assert all(part.shape == (8,) and np.issubdtype(part.dtype, np.integer) for part in obs)
        for i in range(env.num_envs):
            assert space.contains(tuple(int(p[i]) for p in obs)), [p[i] for p in obs]
        obs, _, dones, infos = env.step(np.ones(8, dtype=int))
        for i in np.flatnonzero(dones):
            terminal = infos[i]["terminal_observation"]
            assert isinstance(terminal, tuple) and space.contains(terminal), terminal
            ends += 1
    assert ends > 0  # always hitting busts within five cards: the terminal observations were checked


def test_evaluate_policy_with_the_optimal_policy():
    optimum = dp.policy_iteration(bm.blackjack_tabular_model())
    env = BlackjackVecEnv(16, seed=4)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no "not wrapped with a Monitor" warning
        returns, lengths = evaluate_policy(
            TablePolicy(optimum.policy), env, n_eval_episodes=4_000, return_episode_rewards=True
        )
    assert len(returns) == 4_000 and min(lengths) >= 1 and set(returns) <= {-1.0, 0.0, 1.0}
    expected = bm.policy_start_value(optimum.policy, bm.Rules(sab=True))
    assert abs(np.mean(returns) - expected) < 4 * np.std(returns) / np.sqrt(len(returns))


def test_get_attr_env_method_env_is_wrapped():
    env = BlackjackVecEnv(3, seed=0, start_states=[FIG_5_3_STATE])
    assert env.get_attr("render_mode") == [None] * 3 and env.render_mode is None
    assert env.get_attr("natural") == [False] * 3 and env.get_attr("sab") == [True] * 3  # Blackjack-v1's default
    assert env.get_attr("exploring_starts", indices=[0, 2]) == [False, False]
    assert env.get_attr("start_states", indices=1) == [[FIG_5_3_STATE]]
    env.reset()
    assert env.get_attr("observation") == [FIG_5_3_STATE] * 3
    obs, *_ = env.step(np.array([HIT, HIT, STICK]))
    assert env.get_attr("observation", indices=[0, 1]) == [tuple(int(p[i]) for p in obs) for i in (0, 1)]
    assert env.env_method("get_wrapper_attr", "sab", indices=[2]) == [True]
    with pytest.raises(AttributeError, match="card lists"):
        env.get_attr("player")
    with pytest.raises(AttributeError, match="start_states"):
        env.set_attr("natural", True)
    with pytest.raises(AttributeError, match="BlackjackVecEnv itself"):
        env.env_method("reset")
    assert env.env_is_wrapped(Monitor) == [True] * 3
    assert env.env_is_wrapped(gym.Wrapper) == [False] * 3
    assert env.env_is_wrapped(ExploringStarts, indices=[0]) == [False]
    assert bm.rules_of(env) == bm.Rules(sab=True)
    np.testing.assert_array_equal(dp.value_iteration(env).V, dp.value_iteration(bm.blackjack_model()).V)  # env.P


# ----------------------------------------------------------------------------------- starts
def test_default_deal_is_gymnasiums(n=50_000):  # 23 hands or more expected in each of the 270 cells
    env = BlackjackVecEnv(n, seed=5)
    dist = bm.initial_distribution()
    np.testing.assert_array_equal(env.initial_state_distrib, dist)
    probs = {int(state): float(dist[state]) for state in np.flatnonzero(dist)}
    first = Counter(states_of(env.reset()).tolist())
    obs, *_ = env.step(np.zeros(n, dtype=int))  # every table sticks and deals again
    again = Counter(states_of(obs).tolist())
    for counts in (first, again):
        assert_frequencies_match(counts, probs, n, sigmas=5.0)  # 270 cells: 4.5 sigma somewhere is 1 in 500
        assert_chi_square_ok(counts, probs, n)


def test_exploring_starts_cover_the_280_states_uniformly():
    n = 280 * 100
    env = BlackjackVecEnv(n, seed=6, exploring_starts=True)
    cells = {bm.state_index(*obs): 1 / 280 for obs in bm.reachable_states()}
    assert env.get_attr("exploring_starts", indices=0) == [True]
    np.testing.assert_array_equal(np.flatnonzero(env.initial_state_distrib), sorted(cells))
    assert env.initial_state_distrib.sum() == pytest.approx(1.0) and env.initial_state_distrib.max() == 1 / 280
    for obs in (env.reset(), env.step(np.zeros(n, dtype=int))[0]):
        counts = Counter(states_of(obs).tolist())
        assert set(counts) == set(cells)
        assert_chi_square_ok(counts, cells, n)


def test_start_states_example_5_3_and_figure_5_3():
    n = 200 * 100
    env = BlackjackVecEnv(n, seed=7, start_states=EXAMPLE_5_3)
    cells = {bm.state_index(*obs): 1 / 200 for obs in EXAMPLE_5_3}
    counts = Counter(states_of(env.reset()).tolist())
    assert set(counts) == set(cells)
    assert_chi_square_ok(counts, cells, n)
    twice = BlackjackVecEnv(1, start_states=[FIG_5_3_STATE, (20, 10, 0), FIG_5_3_STATE]).initial_state_distrib
    assert twice[bm.state_index(*FIG_5_3_STATE)] == pytest.approx(2 / 3)  # a repeated state counts twice
    assert twice[bm.state_index(20, 10, 0)] == pytest.approx(1 / 3)
    single = BlackjackVecEnv(4, seed=7, start_states=[FIG_5_3_STATE])
    for obs in (single.reset(), single.step(np.zeros(4, dtype=int))[0]):
        assert set(zip(*(p.tolist() for p in obs), strict=True)) == {FIG_5_3_STATE}


def test_figure_5_3_state_value_by_playing():
    target = bm.threshold_policy(20)
    exact = dp.policy_evaluation(bm.blackjack_model(), target)[bm.state_index(*FIG_5_3_STATE)]
    rewards = play(BlackjackVecEnv(2048, seed=8, start_states=[FIG_5_3_STATE]), target, 200_000)
    assert abs(rewards.mean() - exact) < 4 * rewards.std() / np.sqrt(rewards.size)


@pytest.mark.parametrize("sab, natural", [(True, False), (False, False), (False, True)])
def test_optimal_policy_from_the_deal_by_playing(sab, natural):
    optimum = dp.policy_iteration(bm.blackjack_tabular_model())
    rewards = play(BlackjackVecEnv(2048, seed=9, sab=sab, natural=natural), optimum.policy, 200_000)
    expected = bm.policy_start_value(optimum.policy, bm.Rules(sab=sab, natural=natural))
    assert abs(rewards.mean() - expected) < 4 * rewards.std() / np.sqrt(rewards.size)


@pytest.mark.parametrize("sab, natural", [(True, False), (False, False), (False, True)])
def test_dealt_naturals_pay_by_the_rules(sab, natural):
    # Only a dealt natural that sticks at once pays by `sab` / `natural`: checked per dealer card.
    rules = bm.Rules(sab=sab, natural=natural)
    env = BlackjackVecEnv(200_000, seed=13, sab=sab, natural=natural)
    player_sum, card, ace = env.reset()
    natural_hand = (player_sum == 21) & (ace == 1)
    _, rewards, dones, _ = env.step(np.zeros(env.num_envs, dtype=int))
    assert dones.all()
    for c in (1, 6, 10):
        got = rewards[natural_hand & (card == c)].astype(np.float64)
        sigma = max(got.std(), 0.05) / np.sqrt(got.size)
        assert got.size > 500 and abs(got.mean() - bm.natural_stick_value(c, rules)) < 4.5 * sigma
    chosen = BlackjackVecEnv(20_000, seed=14, start_states=[(21, 6, 1)], sab=sab, natural=natural)
    chosen.reset()
    _, rewards, _, _ = chosen.step(np.zeros(chosen.num_envs, dtype=int))
    assert rewards.max() <= 1.0  # a chosen soft 21 is a hand reached in play: never a natural's 1.5


def test_set_options_start_applies_to_one_reset():
    env = BlackjackVecEnv(3, seed=0)
    env.set_options([{"start": (21, 10, 0)}, {}, {"start": FIG_5_3_STATE}])
    obs = env.reset()
    assert env.get_attr("observation", indices=[0, 2]) == [(21, 10, 0), FIG_5_3_STATE]
    obs, rewards, dones, infos = env.step(np.array([HIT, STICK, HIT]))
    assert dones[0] and rewards[0] == -1.0 and infos[0]["terminal_observation"][0] > 21  # hard 21 always busts
    assert not dones[2] and int(obs[1][2]) == 2  # a soft 13 never busts
    with pytest.raises(ValueError, match=r"\(11, 5, 1\)"):  # refused when given, not at the reset
        env.set_options({"start": (11, 5, 1)})


# ------------------------------------------------------------------------------ the game itself
@pytest.mark.parametrize(
    ("start", "action"),
    [
        ((16, 10, 0), STICK),
        ((18, 1, 1), STICK),
        ((21, 1, 1), STICK),
        ((12, 4, 0), STICK),
        ((11, 6, 0), HIT),
        ((16, 10, 1), HIT),
        (FIG_5_3_STATE, HIT),
        ((16, 10, 0), HIT),
        ((4, 3, 0), HIT),
    ],
)
def test_step_distribution_matches_the_model(start, action):
    n = 20_000
    env = BlackjackVecEnv(n, seed=1000 * start[0] + 10 * start[1] + 2 * start[2] + action, start_states=[start])
    env.reset()
    obs, rewards, dones, infos = env.step(np.full(n, action))
    observed = Counter(zip(landed(obs, dones, infos).tolist(), rewards.tolist(), strict=True))
    probs: dict = {}
    for p, nxt, reward, _terminated in bm.blackjack_model()[bm.state_index(*start)][action]:
        probs[(nxt, reward)] = probs.get((nxt, reward), 0.0) + p
    assert_frequencies_match(observed, probs, n)
    assert_chi_square_ok(observed, probs, n)


# ------------------------------------------------------------------------------------ seeding
def run(env: BlackjackVecEnv, n_steps: int = 100, action_seed: int = 0) -> list[tuple]:
    rng = np.random.default_rng(action_seed)
    record = [tuple(tuple(p.tolist()) for p in env.reset())]
    for _ in range(n_steps):
        obs, rewards, dones, infos = env.step(rng.integers(0, 2, size=env.num_envs))
        last = tuple(info.get("terminal_observation") for info in infos)
        record.append((tuple(tuple(p.tolist()) for p in obs), tuple(rewards.tolist()), tuple(dones.tolist()), last))
    return record


@pytest.mark.parametrize("kwargs", [{}, {"exploring_starts": True}, {"start_states": EXAMPLE_5_3}])
def test_same_seed_same_trajectories(kwargs):
    first = run(BlackjackVecEnv(8, seed=123, **kwargs))
    assert run(BlackjackVecEnv(8, seed=123, **kwargs)) == first
    assert run(BlackjackVecEnv(8, seed=124, **kwargs)) != first


def test_seed_applies_at_the_next_reset():
    env = BlackjackVecEnv(8)
    assert env.seed(77) == list(range(77, 85))
    first = run(env)
    run(env, action_seed=5)  # move the generator on
    env.seed(77)
    assert run(env) == first
    other = BlackjackVecEnv(8, seed=1)
    run(other)
    other.seed(77)
    assert run(other) == first
    env.seed(78)
    assert run(env) != first


def test_exploring_starts_and_start_states_together_are_refused():
    with pytest.raises(ValueError, match="not both"):
        BlackjackVecEnv(2, exploring_starts=True, start_states=[FIG_5_3_STATE])
