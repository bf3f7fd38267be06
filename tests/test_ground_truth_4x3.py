"""Dynamic programming on the 4x3 world reproduces Russell & Norvig's figures (Artificial Intelligence: A Modern
Approach, 3rd ed., Section 17.1: the optimal policy of Figure 17.2 for R = -0.04 and the utilities of Figure 17.3,
gamma 1)."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import envs
from sb3_mc.dp import policy_evaluation, policy_iteration, value_iteration
from sb3_mc.text import grid_layout, policy_picture, side_by_side, utilities, value_picture

ROOT = Path(__file__).resolve().parents[1]
OPTIMAL_PICTURE = "> > > *\n^ # ^ *\n^ < < <"
# R&N utilities at gamma = 1, row by row; NaN marks the obstacle.
U_GAMMA_1 = np.array([0.8116, 0.8678, 0.9178, 1.0, 0.7616, np.nan, 0.6603, -1.0, 0.7053, 0.6553, 0.6114, 0.3879])
U_GAMMA_0999 = np.array([0.8080, 0.8654, 0.9165, 1.0, 0.7570, np.nan, 0.6584, -1.0, 0.6997, 0.6488, 0.6047, 0.3815])


@pytest.mark.parametrize(("gamma", "expected"), [(1.0, U_GAMMA_1), (0.999, U_GAMMA_0999)])
@pytest.mark.parametrize("solver", [value_iteration, policy_iteration])
def test_utilities_and_policy_match_russell_norvig(solver, gamma, expected):
    env = envs.GridWorldEnv()
    result = solver(env, gamma=gamma)
    layout = grid_layout(env)
    u = utilities(layout, result.V, gamma)
    free = ~np.isnan(expected)
    np.testing.assert_allclose(u[free], expected[free], atol=1e-3)
    assert policy_picture(layout, result.policy) == OPTIMAL_PICTURE


def test_q_star_gaps_of_the_hard_cells():
    q = value_iteration(envs.GridWorldEnv(), gamma=1.0).Q
    assert q[6, 0] == pytest.approx(0.7003, abs=1e-4) and q[6, 3] == pytest.approx(0.6811, abs=1e-4)
    assert q[10, 3] == pytest.approx(0.6514, abs=1e-4) and q[10, 0] == pytest.approx(0.6325, abs=1e-4)
    assert q[11, 3] == pytest.approx(0.4279, abs=1e-4) and q[11, 2] == pytest.approx(0.4103, abs=1e-4)


def test_random_policy_value_and_looping_policy():
    env = envs.GridWorldEnv()
    model_v = value_iteration(env, gamma=1.0).V
    optimal = value_iteration(env, gamma=1.0).policy
    np.testing.assert_allclose(policy_evaluation(env, optimal, gamma=1.0), model_v, atol=1e-8)
    always_left = np.full(12, 3)
    v = policy_evaluation(env, always_left, gamma=1.0)
    assert np.isneginf(v[8]) and np.isneginf(v[0])


def test_dp_works_through_the_registered_env_and_the_vec_env():
    import gymnasium as gym

    v_scalar = value_iteration(gym.make("GridWorld4x3-v0"), gamma=0.999).V
    v_vec = value_iteration(envs.GridWorldVecEnv(4), gamma=0.999).V
    np.testing.assert_array_equal(v_scalar, v_vec)


def test_text_pictures():
    layout = grid_layout(envs.GridWorldEnv())
    values = np.arange(12, dtype=float)
    values[9] = np.nan
    picture = value_picture(layout, values, digits=1)
    assert picture.splitlines()[1].split() == ["4.0", "#", "6.0", "-1"]
    assert picture.splitlines()[2].split() == ["8.0", ".", "10.0", "11.0"]
    unknown = np.zeros(12, dtype=bool)
    unknown[11] = True
    assert policy_picture(layout, np.zeros(12, dtype=int), unknown).splitlines()[2] == "^ ^ ^ ?"
    assert side_by_side("a\nbb", "c", gap=2) == "a   c\nbb"


def test_demo_prints_the_world_and_its_solution():
    out = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "demo_world.py"), "--no-train"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    assert "- - - *\n- # - *\nO - - -" in out
    for line in OPTIMAL_PICTURE.splitlines():
        assert line in out
    assert "0.8116" in out and "0.3879" in out
