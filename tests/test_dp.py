"""Tests for the dynamic-programming ground truth in ``sb3_mc.dp``."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import SubprocVecEnv

from sb3_mc.dp import (
    DPResult,
    TabularModel,
    greedy_policy,
    optimal_actions,
    policy_evaluation,
    policy_iteration,
    tabular_model,
    value_iteration,
)

LEFT, DOWN, RIGHT, UP = 0, 1, 2, 3  # FrozenLake action indices


@pytest.fixture(scope="module")
def frozen_lake() -> gym.Env:
    env = gym.make("FrozenLake-v1", is_slippery=True)
    yield env
    env.close()


def iterative_evaluation(model: TabularModel, policy: np.ndarray, sweeps: int = 20_000) -> np.ndarray:
    """Reference: V <- R_pi + P_pi V from V = 0 (converges to the exact value for these policies)."""
    states = np.arange(model.n_states)
    P_pi = model.P_cont[states, policy]
    R_pi = model.R[states, policy]
    V = np.zeros(model.n_states)
    for _ in range(sweeps):
        V = R_pi + P_pi @ V
    return V


def chain(transitions: dict[int, list[tuple[float, int, float, bool]]]) -> dict:
    """A single-action toy-text P from {state: [(prob, next_state, reward, terminated), ...]}."""
    return {s: {0: entries} for s, entries in transitions.items()}


# --------------------------------------------------------------------------- model construction


def test_tabular_model_from_env_through_wrappers(frozen_lake: gym.Env) -> None:
    assert frozen_lake.unwrapped is not frozen_lake  # gym.make wraps (TimeLimit, OrderEnforcing, ...)
    model = tabular_model(frozen_lake)
    assert (model.n_states, model.n_actions) == (16, 4)
    assert model.P_cont.shape == (16, 4, 16) and model.R.shape == (16, 4)
    # Terminal self-loops (holes, goal) carry terminated=True, so they do not continue.
    assert np.all(model.P_cont[5] == 0) and np.all(model.P_cont[15] == 0)
    # From 14, RIGHT reaches the goal (reward 1, terminated) with prob 1/3.
    assert model.R[14, RIGHT] == pytest.approx(1 / 3)
    assert model.P_cont[14, RIGHT].sum() == pytest.approx(2 / 3)
    # Duplicate next states (bumping into walls) are accumulated.
    assert model.P_cont[0, LEFT, 0] == pytest.approx(2 / 3)
    assert not model.P_cont.flags.writeable


def test_tabular_model_accepts_dict_list_and_model() -> None:
    as_dict = {0: {0: [(0.5, 0, -1.0, False), (0.5, 1, 2.0, True)]}, 1: {0: [(1.0, 1, 0.0, True)]}}
    as_list = [[[(0.5, 0, -1.0, False), (0.5, 1, 2.0, True)]], [[(1.0, 1, 0.0, True)]]]
    m1, m2 = tabular_model(as_dict), tabular_model(as_list)
    np.testing.assert_array_equal(m1.P_cont, m2.P_cont)
    np.testing.assert_array_equal(m1.R, m2.R)
    np.testing.assert_allclose(m1.R[:, 0], [0.5, 0.0])
    np.testing.assert_allclose(m1.P_cont[0, 0], [0.5, 0.0])
    assert tabular_model(m1) is m1


def test_probabilities_not_summing_to_one_raise() -> None:
    P = {0: {0: [(1.0, 1, 0.0, False)]}, 1: {0: [(0.4, 0, 0.0, False), (0.3, 1, 0.0, True)]}}
    with pytest.raises(ValueError, match=r"state 1.*action 0"):
        tabular_model(P)


@pytest.mark.parametrize(
    ("P", "pattern"),
    [
        ({0: {0: [(1.0, 0, 0.0, True)], 1: [(1.0, 0, 0.0, True)]}, 1: {0: [(1.0, 0, 0.0, True)]}}, "state 1"),
        ({0: {0: [(1.0, 2, 0.0, False)]}, 1: {0: [(1.0, 0, 0.0, True)]}}, "next state 2 out of range"),
        ({0: {0: [(1.5, 0, 0.0, True), (-0.5, 1, 0.0, True)]}, 1: {0: [(1.0, 1, 0.0, True)]}}, "state 0"),
        ({0: {0: [(1.0, 0, 0.0)]}}, r"P\[0\]\[0\]"),
    ],
    ids=["missing-action", "next-state-out-of-range", "negative-prob", "short-tuple"],
)
def test_malformed_models_raise(P: dict, pattern: str) -> None:
    with pytest.raises(ValueError, match=pattern):
        tabular_model(P)


def test_env_without_model_raises() -> None:
    env = gym.make("Blackjack-v1")
    with pytest.raises(ValueError, match=r"no model.*P\[s\]\[a\]"):
        tabular_model(env)
    with pytest.raises(ValueError, match="no model"):
        value_iteration(env)
    env.close()


@pytest.mark.parametrize("gamma", [0.0, 1.5, -0.1, float("nan")])
def test_gamma_out_of_range_raises(frozen_lake: gym.Env, gamma: float) -> None:
    with pytest.raises(ValueError, match=r"gamma must be in \(0, 1\]"):
        value_iteration(frozen_lake, gamma=gamma)
    with pytest.raises(ValueError, match=r"gamma must be in \(0, 1\]"):
        policy_iteration(frozen_lake, gamma=gamma)
    with pytest.raises(ValueError, match=r"gamma must be in \(0, 1\]"):
        policy_evaluation(frozen_lake, np.zeros(16, dtype=np.int64), gamma=gamma)


def test_policy_validation(frozen_lake: gym.Env) -> None:
    with pytest.raises(ValueError, match="shape"):
        policy_evaluation(frozen_lake, np.zeros(15, dtype=np.int64))
    with pytest.raises(ValueError, match="out of range"):
        policy_evaluation(frozen_lake, np.full(16, 4))
    with pytest.raises(ValueError, match="out of range"):
        policy_evaluation(frozen_lake, np.full(16, -1))
    with pytest.raises(ValueError, match="integer"):
        policy_evaluation(frozen_lake, np.full(16, 0.5))


# --------------------------------------------------------------------------- greedy policy


def test_stochastic_policy_evaluation(frozen_lake: gym.Env) -> None:
    model = tabular_model(frozen_lake)
    uniform = np.full((16, 4), 0.25)
    for gamma in (0.9, 1.0):
        exact = policy_evaluation(frozen_lake, uniform, gamma=gamma)
        v = np.zeros(16)  # iterative policy evaluation (Sutton & Barto 4.1) of the equiprobable policy
        for _ in range(5000):
            v = (uniform * (model.R + gamma * (model.P_csr @ v).reshape(16, 4))).sum(axis=1)
        np.testing.assert_allclose(exact, v, atol=1e-10)
    assert round(float(policy_evaluation(frozen_lake, uniform, gamma=0.9)[0]), 4) == 0.0045
    policy = np.array([0, 3, 3, 3, 0, 0, 0, 0, 3, 1, 0, 0, 0, 2, 1, 0])
    np.testing.assert_array_equal(  # one-hot probabilities are the deterministic policy
        policy_evaluation(frozen_lake, np.eye(4)[policy], gamma=1.0), policy_evaluation(frozen_lake, policy, gamma=1.0)
    )
    up_forever = np.eye(4)[np.full(16, UP)]  # at gamma 1 valued from the structure of its chain, as deterministic
    up = policy_evaluation(frozen_lake, np.full(16, UP), gamma=1.0)
    np.testing.assert_array_equal(policy_evaluation(frozen_lake, up_forever, gamma=1.0), up)


@pytest.mark.parametrize(
    ("probs", "match"),
    [
        (np.full((16, 3), 1 / 3), r"must have shape \(16, 4\), got \(16, 3\)"),
        (np.full((16, 4), 0.3), "the action probabilities of state 0 are .*: each row must be >= 0 and sum to 1"),
        (np.vstack([np.full((15, 4), 0.25), [[1.5, -0.5, 0, 0]]]), "state 15 are \\[1.5, -0.5"),
        (np.vstack([np.full((15, 4), 0.25), [[np.nan, 1, 0, 0]]]), "state 15"),
    ],
)
def test_stochastic_policy_validation(frozen_lake: gym.Env, probs: np.ndarray, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        policy_evaluation(frozen_lake, probs)


def test_greedy_policy_ties_pick_lowest_index() -> None:
    Q = np.array(
        [
            [1.0, 3.0, 3.0, 2.0],
            [5.0, 5.0, 5.0, 5.0],
            [0.0, 1.0, 1.0 + 1e-12, 1.0],  # within tol of the max -> lowest index wins
            [0.0, 1.0, 1.0 + 1e-6, 1.0],  # a real difference -> the true argmax
            [-np.inf, -np.inf, -np.inf, -np.inf],
            [np.nan, 0.0, 2.0, 2.0],
        ]
    )
    policy = greedy_policy(Q)
    np.testing.assert_array_equal(policy, [1, 0, 1, 2, 0, 2])
    assert policy.dtype == np.int64


def test_optimal_actions_mark_every_action_of_a_tie() -> None:
    Q = np.array(
        [
            [1.0, 3.0, 3.0, 2.0],
            [0.0, 1.0, 1.0 + 1e-12, 1.0],  # within 1e-9: all three tie
            [0.0, 1.0, 1.0 + 1e-6, 1.0],  # a real difference: one optimal action
            [np.nan, 0.0, 2.0, 2.0],  # NaN is never optimal
        ]
    )
    expected = [[0, 1, 1, 0], [0, 1, 1, 1], [0, 0, 1, 0], [0, 0, 1, 1]]
    np.testing.assert_array_equal(optimal_actions(Q), np.array(expected, dtype=bool))
    np.testing.assert_array_equal(optimal_actions(Q, tol=1e-5)[2], [False, True, True, True])
    assert all(optimal_actions(Q)[np.arange(4), greedy_policy(Q)])  # the greedy action is one of them
    with pytest.raises(ValueError, match=r"Q must have shape \(S, A\)"):
        optimal_actions(np.zeros(4))


# --------------------------------------------------------------------------- FrozenLake


@pytest.mark.parametrize("gamma", [0.99, 1.0])
def test_frozen_lake_vi_and_pi_agree(frozen_lake: gym.Env, gamma: float) -> None:
    vi = value_iteration(frozen_lake, gamma=gamma)
    pi = policy_iteration(frozen_lake, gamma=gamma)
    assert isinstance(vi, DPResult) and isinstance(pi, DPResult)
    assert vi.iterations > 1 and pi.iterations >= 1
    np.testing.assert_allclose(vi.V, pi.V, atol=1e-6)
    np.testing.assert_array_equal(vi.policy, pi.policy)
    assert vi.policy.dtype == np.int64 and vi.policy.shape == (16,)
    np.testing.assert_allclose(vi.Q.max(axis=1), vi.V, atol=1e-9)
    # The policy-evaluation of VI's greedy policy reproduces VI's values.
    np.testing.assert_allclose(policy_evaluation(frozen_lake, vi.policy, gamma=gamma), vi.V, atol=1e-6)


def test_frozen_lake_undiscounted_optimum(frozen_lake: gym.Env) -> None:
    # Optimal success probability from the start of slippery 4x4 FrozenLake is exactly 14/17 ~ 0.8235.
    vi = value_iteration(frozen_lake, gamma=1.0)
    assert vi.V[0] == pytest.approx(14 / 17, abs=1e-6)
    assert vi.V[0] == pytest.approx(0.8235, abs=1e-4)
    exact = policy_evaluation(frozen_lake, vi.policy, gamma=1.0)
    assert exact[0] == pytest.approx(14 / 17, abs=1e-12)
    assert np.all(exact[[5, 7, 11, 12, 15]] == 0.0)  # holes and goal are terminal


@pytest.mark.parametrize(
    ("map_name", "make_policy"),
    [
        ("4x4", lambda opt: np.full(16, UP)),  # top row is closed: never terminates, value 0
        ("4x4", lambda opt: np.where(np.arange(16) == 0, UP, opt)),  # others fall into it sometimes
        ("4x4", lambda opt: np.full(16, RIGHT)),
        ("4x4", lambda opt: np.full(16, LEFT)),
        ("8x8", lambda opt: np.where(np.arange(64) < 8, UP, opt)),
    ],
    ids=["up", "optimal-but-up-at-0", "right", "left", "8x8-top-row-up"],
)
def test_frozen_lake_improper_policies_match_iterative_evaluation(map_name: str, make_policy) -> None:
    env = gym.make("FrozenLake-v1", map_name=map_name, is_slippery=True)
    model = tabular_model(env)
    optimal = value_iteration(model, gamma=0.99).policy
    policy = make_policy(optimal)
    V = policy_evaluation(model, policy, gamma=1.0)
    assert np.all(np.isfinite(V))
    np.testing.assert_allclose(V, iterative_evaluation(model, policy), atol=1e-6)
    env.close()


def test_frozen_lake_up_policy_is_improper(frozen_lake: gym.Env) -> None:
    # Sanity check that the "up" case above really exercises the never-terminating branch.
    model = tabular_model(frozen_lake)
    states = np.arange(16)
    P_pi = model.P_cont[states, np.full(16, UP)]
    survival = np.linalg.matrix_power(P_pi, 1000).sum(axis=1)
    np.testing.assert_allclose(survival[:4], 1.0)
    V = policy_evaluation(model, np.full(16, UP), gamma=1.0)
    np.testing.assert_array_equal(V[:4], 0.0)
    assert np.any(V > 0)


def test_frozen_lake_improper_not_slippery() -> None:
    env = gym.make("FrozenLake-v1", is_slippery=False)
    V = policy_evaluation(env, np.full(16, LEFT), gamma=1.0)  # bumps into the left wall forever
    np.testing.assert_array_equal(V, 0.0)
    vi = value_iteration(env, gamma=1.0)
    pi = policy_iteration(env, gamma=1.0)
    assert vi.V[0] == pytest.approx(1.0) and pi.V[0] == pytest.approx(1.0)
    env.close()


# --------------------------------------------------------------------------- CliffWalking and Taxi


def test_cliff_walking_undiscounted_start_value() -> None:
    env = gym.make("CliffWalking-v1")
    vi = value_iteration(env, gamma=1.0)
    pi = policy_iteration(env, gamma=1.0)
    assert vi.V[36] == pytest.approx(-13.0, abs=1e-9)
    assert pi.V[36] == -13.0
    np.testing.assert_allclose(policy_evaluation(env, vi.policy, gamma=1.0), vi.V, atol=1e-9)
    # A policy walking into the top wall forever costs -1 per step: -inf everywhere.
    assert np.all(policy_evaluation(env, np.zeros(48, dtype=np.int64), gamma=1.0) == -np.inf)
    env.close()


def test_taxi_discounted() -> None:
    env = gym.make("Taxi-v4")
    vi = value_iteration(env, gamma=0.9)
    assert vi.iterations < 1000
    pi = policy_iteration(env, gamma=0.9)
    np.testing.assert_allclose(pi.V, vi.V, atol=1e-6)
    np.testing.assert_allclose(policy_evaluation(env, pi.policy, gamma=0.9), vi.V, atol=1e-6)
    env.close()


# --------------------------------------------------------------------------- synthetic improper chains


def test_never_terminating_negative_loop() -> None:
    # 0 loops on itself with reward -1; 1 moves into 0 with prob 0.5, terminates otherwise; 2 terminates.
    P = chain(
        {
            0: [(1.0, 0, -1.0, False)],
            1: [(0.5, 0, 0.0, False), (0.5, 2, 3.0, True)],
            2: [(1.0, 2, 0.0, True)],
        }
    )
    policy = np.zeros(3, dtype=np.int64)
    V1 = policy_evaluation(P, policy, gamma=1.0)
    assert V1[0] == -np.inf and V1[1] == -np.inf and V1[2] == 0.0
    V09 = policy_evaluation(P, policy, gamma=0.9)
    assert V09[0] == pytest.approx(-1 / (1 - 0.9))
    assert V09[0] == pytest.approx(-10.0)
    assert V09[1] == pytest.approx(1.5 + 0.9 * 0.5 * -10.0)
    vi = value_iteration(P, gamma=0.9)
    np.testing.assert_allclose(vi.V, V09, atol=1e-8)
    with pytest.raises(RuntimeError, match="did not converge.*gamma < 1"):
        value_iteration(P, gamma=1.0, max_iterations=200)


def test_positive_negative_and_mixed_infinite_values() -> None:
    P = chain(
        {
            0: [(1.0, 0, 2.0, False)],  # +inf loop
            1: [(1.0, 1, -2.0, False)],  # -inf loop
            2: [(0.5, 0, 0.0, False), (0.5, 1, 0.0, False)],  # can reach both -> nan
            3: [(1.0, 4, 1.0, False)],  # alternating +1 / -1: partial sums oscillate -> nan
            4: [(1.0, 3, -1.0, False)],
            5: [(1.0, 6, 1.0, False)],  # alternating +1 / -3: mean -1 per step -> -inf
            6: [(1.0, 5, -3.0, False)],
            7: [(0.25, 0, 0.0, False), (0.75, 8, 0.0, True)],  # may reach the +inf loop -> +inf
            8: [(1.0, 8, 0.0, True)],
        }
    )
    V = policy_evaluation(P, np.zeros(9, dtype=np.int64), gamma=1.0)
    assert V[0] == np.inf and V[1] == -np.inf and np.isnan(V[2])
    assert np.isnan(V[3]) and np.isnan(V[4])
    assert V[5] == -np.inf and V[6] == -np.inf
    assert V[7] == np.inf and V[8] == 0.0


def test_transient_rewards_inside_closed_set_are_finite() -> None:
    # 0 -> 1 (reward -1) -> 2 (reward 5) -> 3, and 3 loops forever with reward 0: never terminates,
    # yet the total reward is finite. 4 mixes: half into that chain, half terminating with reward 2.
    P = chain(
        {
            0: [(1.0, 1, -1.0, False)],
            1: [(1.0, 2, 5.0, False)],
            2: [(1.0, 3, 0.0, False)],
            3: [(1.0, 3, 0.0, False)],
            4: [(0.5, 0, 0.0, False), (0.5, 4, 2.0, True)],
        }
    )
    V = policy_evaluation(P, np.zeros(5, dtype=np.int64), gamma=1.0)
    np.testing.assert_allclose(V, [4.0, 5.0, 0.0, 0.0, 0.5 * 2.0 + 0.5 * 4.0])


def test_policy_iteration_escapes_infinite_loop() -> None:
    # Action 0 loops forever at -1 (looks best by immediate reward), action 1 terminates at -5.
    P = {
        0: {0: [(1.0, 0, -1.0, False)], 1: [(1.0, 1, -5.0, True)]},
        1: {0: [(1.0, 1, 0.0, True)], 1: [(1.0, 1, 0.0, True)]},
    }
    pi = policy_iteration(P, gamma=1.0)
    np.testing.assert_array_equal(pi.policy, [1, 0])
    np.testing.assert_allclose(pi.V, [-5.0, 0.0])
    assert np.all(np.isfinite(pi.Q))
    assert pi.iterations == 2
    vi = value_iteration(P, gamma=1.0)
    np.testing.assert_allclose(vi.V, pi.V)
    np.testing.assert_array_equal(vi.policy, pi.policy)


def test_policy_iteration_reports_unavoidable_infinity() -> None:
    # No action ever terminates from state 0: the optimal value itself is -inf; Q stays finite.
    P = {0: {0: [(1.0, 0, -1.0, False)], 1: [(1.0, 0, -2.0, False)]}}
    pi = policy_iteration(P, gamma=1.0)
    assert pi.V[0] == -np.inf
    assert np.all(np.isfinite(pi.Q))
    np.testing.assert_array_equal(pi.policy, [0])


def test_policy_iteration_escape_through_infinite_states() -> None:
    # Start policy (argmax R): 0 loops at -1 forever, 1 falls back into 0 half of the time, so every state is
    # -inf. A flat -1e12 for all of them would make 0 -> 1 look no better than looping; the graded surrogate
    # (1 is only half as bad as 0) reveals the way out.
    P = {
        0: {0: [(1.0, 0, -1.0, False)], 1: [(1.0, 1, -2.0, False)]},
        1: {0: [(0.5, 2, 0.0, True), (0.5, 0, 0.0, False)], 1: [(1.0, 1, -1.0, False)]},
        2: {0: [(1.0, 2, 0.0, True)], 1: [(1.0, 2, 0.0, True)]},
    }
    start = greedy_policy(tabular_model(P).R)
    assert np.all(policy_evaluation(P, start, gamma=1.0)[:2] == -np.inf)
    pi = policy_iteration(P, gamma=1.0)
    np.testing.assert_array_equal(pi.policy[:2], [1, 0])
    np.testing.assert_allclose(pi.V, [-4.0, -2.0, 0.0])
    np.testing.assert_allclose(value_iteration(P, gamma=1.0).V, pi.V, atol=1e-8)


def test_policy_iteration_finds_zero_reward_cycle() -> None:
    # 0 and 1 can circle forever at reward 0 (value 0) or go to 2, which terminates at -1. The start policy
    # (lowest index on ties) goes to 2; the cycle actions then only tie in Q, so plain greedy improvement
    # stalls at V = -1 and the zero-reward-cycle test has to find the better policy.
    P = {
        0: {0: [(1.0, 2, 0.0, False)], 1: [(1.0, 1, 0.0, False)]},
        1: {0: [(1.0, 2, 0.0, False)], 1: [(1.0, 0, 0.0, False)]},
        2: {0: [(1.0, 2, -1.0, True)], 1: [(1.0, 2, -1.0, True)]},
    }
    pi = policy_iteration(P, gamma=1.0)
    np.testing.assert_allclose(pi.V, [0.0, 0.0, -1.0])
    np.testing.assert_array_equal(pi.policy, [1, 1, 0])
    np.testing.assert_allclose(value_iteration(P, gamma=1.0).V, pi.V)


def test_an_env_id_or_a_dummy_vec_env_gives_its_env_s_model():
    expected = value_iteration(gym.make("FrozenLake-v1")).V
    assert np.array_equal(value_iteration("FrozenLake-v1").V, expected)
    assert np.array_equal(value_iteration(make_vec_env("FrozenLake-v1", n_envs=2)).V, expected)
    assert value_iteration("GridWorld4x3-v0").V[8] == pytest.approx(0.7453, abs=1e-4)  # sb3-mc's ids, bare


def test_envs_without_a_model_here_say_where_to_find_one():
    with pytest.raises(ValueError, match=r"blackjack_model\.blackjack_tabular_model\(\) is its model"):
        value_iteration("Blackjack-v1")
    venv = make_vec_env("FrozenLake-v1", n_envs=1, vec_env_cls=SubprocVecEnv)
    try:
        with pytest.raises(ValueError, match="SubprocVecEnv does not give its envs' model here.*pass the env id"):
            value_iteration(venv)
    finally:
        venv.close()


@pytest.mark.parametrize("kwargs", [{"is_slippery": False}, {"map_name": "8x8"}, {}])
def test_the_policy_of_value_iteration_at_gamma_1_ends_where_the_optimum_does(kwargs):
    # Without slips, bumping into a wall ties with moving on at gamma = 1 (both worth V* = 1): the lowest-index
    # tie walked LEFT into the wall from the start, a policy worth 0.
    env = gym.make("FrozenLake-v1", **kwargs)
    result = value_iteration(env, gamma=1.0)
    np.testing.assert_allclose(policy_evaluation(env, result.policy, gamma=1.0), result.V, atol=1e-9)
    assert np.all(optimal_actions(result.Q)[np.arange(len(result.policy)), result.policy])  # still greedy
    if kwargs == {"is_slippery": False}:
        assert result.V[0] == 1.0 and policy_evaluation(env, greedy_policy(result.Q), gamma=1.0)[0] == 0.0


def test_below_gamma_1_the_policy_of_value_iteration_is_the_lowest_index_tie():
    result = value_iteration(gym.make("FrozenLake-v1", is_slippery=False), gamma=0.9)
    np.testing.assert_array_equal(result.policy, greedy_policy(result.Q))


# ------------------------------------------------------------------------- an env's model as arrays
class Corridor(gym.Env):
    """Five cells in a row, 0 LEFT and 1 RIGHT, slipping back with probability 0.25; leaving cell 4 pays +1.

    It gives its model both ways: ``P`` and ``model_arrays()`` (the contract of ``sb3_mc.dp``), or only ``P``
    when ``arrays`` is False (then ``model_arrays()`` says None).
    """

    observation_space = gym.spaces.Discrete(5)
    action_space = gym.spaces.Discrete(2)

    def __init__(self, arrays: bool = True) -> None:
        self.arrays = arrays
        self.P_reads = 0

    def _outcomes(self, s: int, a: int) -> list[tuple[float, int, float, bool]]:
        forward = min(s + 1, 4) if a == 1 else max(s - 1, 0)
        back = max(s - 1, 0)
        if s == 4 and a == 1:
            return [(0.75, 4, 1.0, True), (0.25, back, -0.1, False)]
        return [(0.75, forward, -0.1, False), (0.25, back, -0.1, False)]

    @property
    def P(self) -> dict:
        self.P_reads += 1
        return {s: {a: self._outcomes(s, a) for a in range(2)} for s in range(5)}

    def model_arrays(self):
        if not self.arrays:
            return None
        next_states = np.zeros((5, 2, 2), dtype=np.int64)
        probs = np.zeros((5, 2, 2))
        rewards = np.zeros((5, 2))
        for s in range(5):
            for a in range(2):
                for k, (prob, nxt, reward, terminated) in enumerate(self._outcomes(s, a)):
                    next_states[s, a, k] = nxt
                    probs[s, a, k] = 0.0 if terminated else prob
                    rewards[s, a] += prob * reward
        return next_states, probs, rewards


def test_an_env_s_model_arrays_are_read_instead_of_its_P():
    env = Corridor()
    from_arrays = tabular_model(gym.wrappers.TimeLimit(env, 100))  # looked up on the unwrapped env
    assert env.P_reads == 0
    from_P = tabular_model(env.P)
    np.testing.assert_array_equal(from_arrays.P_cont, from_P.P_cont)  # cell 0 slips back into itself: merged
    np.testing.assert_array_equal(from_arrays.R, from_P.R)
    assert from_arrays.P_cont[0, 0, 0] == 1.0
    only_P = Corridor(arrays=False)
    np.testing.assert_array_equal(tabular_model(only_P).P_cont, from_P.P_cont)
    assert only_P.P_reads == 1


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda n, p, r: (n, p), "must give \\(next_states, probs, rewards\\)"),
        (lambda n, p, r: (n, p[..., 0], r), "probs must have shape \\(S, A, K\\)"),
        (lambda n, p, r: (n.astype(float), p, r), "next_states must be integers"),
        (lambda n, p, r: (n[:, :, :1, None], p, r), "do not fit probs"),
        (lambda n, p, r: (n, np.where(p > 0, -p, p), r), "finite and >= 0"),
        (lambda n, p, r: (n, p * 2, r), "sum to more than 1"),
        (lambda n, p, r: (n + 5, p, r), "outside 0..4"),
        (lambda n, p, r: (n, p, r * np.inf), "rewards must be finite"),
    ],
)
def test_malformed_model_arrays_are_refused(change, message):
    arrays = Corridor().model_arrays()
    env = Corridor()
    env.model_arrays = lambda: change(*arrays)
    with pytest.raises(ValueError, match=f"model_arrays\\(\\).*{message}"):
        tabular_model(env)
