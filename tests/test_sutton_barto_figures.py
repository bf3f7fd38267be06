"""Tests of the chapter 5 figure scripts (examples/sutton_barto): their numbers, their PNGs, Example 5.5's env.

Bounds come from measurement over seeds 0-5 (the tests use seed 0): Figure 5.1's RMSE after 500,000 episodes
was 0.023-0.028 over the 200 cells (the usable-ace cells, rare on Gymnasium's deal, dominate; 0.008-0.011
without them); Figure 5.3's ratio ordinary/weighted MSE was 8-61 at 1 episode, 1.6-1.9 at 10 and 1.0-1.4 at
100 (the estimators' asymptotic variances are close); Figure 5.4's ordinary estimates after 10^6 episodes
were off from 1 by more than 0.01 in every run of every seed.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from doc_shell import run_command
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.vec_env import DummyVecEnv
from test_off_policy_prediction import EpisodeRecorder, padded

import envs
from sb3_mc import MonteCarloPrediction, dp
from sb3_mc import blackjack_model as bm
from sb3_mc.common.importance_sampling import (
    backward_products,
    importance_ratios,
    ordinary_estimates,
    weighted_estimates,
)

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # the figure scripts live in examples/sutton_barto
    sys.path.insert(0, str(ROOT))

from examples.sutton_barto import figure_5_1, figure_5_2, figure_5_3, figure_5_4  # noqa: E402
from examples.sutton_barto.one_state_env import LEFT, RIGHT, OneStateEnv  # noqa: E402


@pytest.fixture(scope="module")
def numbers_5_1() -> dict:
    return figure_5_1.figure_5_1_numbers()


@pytest.fixture(scope="module")
def numbers_5_2() -> dict:
    return figure_5_2.figure_5_2_numbers()


@pytest.fixture(scope="module")
def numbers_5_3() -> dict:
    return figure_5_3.figure_5_3_numbers()


@pytest.fixture(scope="module")
def numbers_5_4() -> dict:
    return figure_5_4.figure_5_4_numbers()


# ---------------------------------------------------------------------------------------------- Figure 5.1
def test_figure_5_1_prediction_approaches_the_exact_values(numbers_5_1):
    early, late = numbers_5_1["errors"]
    assert numbers_5_1["episodes"][0] >= 10_000 and numbers_5_1["episodes"][1] >= 500_000
    assert late["unvisited all"] == 0
    assert late["rmse all"] < 0.04 and late["rmse no usable ace"] < 0.015 and late["max_error all"] < 0.2
    assert early["rmse all"] > 2 * late["rmse all"]  # 10,000 episodes are visibly rougher, as in the book
    exact = numbers_5_1["exact"]
    assert exact[bm.state_index(21, 5, 0)] > 0.85 and exact[bm.state_index(13, 5, 0)] < -0.5  # the book's shape


# ---------------------------------------------------------------------------------------------- Figure 5.2
def test_figure_5_2_control_finds_the_books_policy(numbers_5_2):
    assert numbers_5_2["agreement"] >= 0.9
    assert 0 <= numbers_5_2["gap"] < 0.01
    assert numbers_5_2["optimum"] == pytest.approx(bm.policy_start_value(bm.FIGURE_5_2_POLICY, bm.Rules(sab=True)))
    assert np.isfinite(numbers_5_2["values"][bm.figure_5_2_cells()]).all()


# ---------------------------------------------------------------------------------------------- Figure 5.3
def test_figure_5_3_exact_value_is_computed():
    assert figure_5_3.exact_value() == pytest.approx(-0.27726, abs=2e-4)  # the book's value, from its simulation


def test_figure_5_3_weighted_is_far_better_early_and_both_converge(numbers_5_3):
    ordinary, weighted = numbers_5_3["ordinary_mse"], numbers_5_3["weighted_mse"]
    assert numbers_5_3["ordinary"].shape == (100, 10_000)
    assert weighted[0] < ordinary[0] / 5  # the first episode
    assert weighted[:10].mean() < ordinary[:10].mean() / 2.5
    assert weighted[9] < ordinary[9] / 1.3
    assert weighted[:100].mean() < ordinary[:100].mean() / 1.3
    assert ordinary[99] < 0.2 and weighted[99] < 0.2
    assert ordinary[-1] < 0.003 and weighted[-1] < 0.003
    exact = numbers_5_3["exact"]
    for estimates in (numbers_5_3["ordinary"], numbers_5_3["weighted"]):
        assert abs(estimates[:, -1].mean() - exact) < 0.01


def test_figure_5_3_episodes_have_the_weights_of_a_uniform_behaviour():
    weights, returns = figure_5_3.off_policy_episodes(runs=4, episodes=2_000, seed=1)
    positive = weights[weights > 0]
    assert np.all(np.log2(positive) == np.round(np.log2(positive)))  # 2**length for the target's episodes
    assert set(np.unique(returns)) <= {-1.0, 0.0, 1.0}
    # P(every action is the target's) = E_pi[0.5**length], from the exact model: p = 0.5 (ends + P_cont p)
    model, target = bm.blackjack_tabular_model(), figure_5_3.target_policy()
    p_cont = model.P_cont[np.arange(bm.N_STATES), target]
    p = np.linalg.solve(np.eye(bm.N_STATES) - 0.5 * p_cont, 0.5 * (1.0 - p_cont.sum(axis=1)))
    share = p[bm.state_index(*figure_5_3.START)]
    assert np.mean(weights > 0) == pytest.approx(share, abs=4 * np.sqrt(share * (1 - share) / weights.size))


@pytest.mark.parametrize("estimator", ["ordinary", "weighted"])
def test_monte_carlo_prediction_gives_the_array_functions_estimates_on_the_same_episodes(estimator):
    # MonteCarloPrediction on Figure 5.3's set-up; its episodes, recorded, through the array functions.
    recorder = EpisodeRecorder(envs.BlackjackVecEnv(32, seed=3, start_states=[figure_5_3.START]))
    model = MonteCarloPrediction(
        figure_5_3.target_policy(), recorder, behaviour_policy="uniform", importance_sampling=estimator, seed=3
    )
    model.learn(6_000)
    episodes = recorder.episodes()
    target = figure_5_3.target_policy()
    taken = [[float(target[s] == a) for s, a in zip(states, actions, strict=True)] for states, actions, _ in episodes]
    target_probs, valid = padded(taken)
    rewards, _ = padded([r for _, _, r in episodes])
    w = backward_products(importance_ratios(target_probs, 0.5, valid))[0]  # every episode starts in START
    g = rewards.sum(axis=0)
    start = bm.state_index(*figure_5_3.START)
    assert model.visit_counts[start] == len(episodes) > 2_000
    expected = ordinary_estimates(w * g)[-1] if estimator == "ordinary" else weighted_estimates(w, w * g)[-1]
    assert model.values[start] == pytest.approx(expected, rel=1e-12)
    if estimator == "weighted":
        assert model.return_weights[start] == pytest.approx(w.sum())


# ---------------------------------------------------------------------------------------------- Figure 5.4
def test_one_state_env_is_a_gymnasium_toy_text_env():
    env = OneStateEnv(render_mode="ansi")
    check_env(env, skip_render_check=True)
    assert env.reset(seed=0) == (0, {"prob": 1.0})
    assert "after start" in env.render()
    assert dp.policy_evaluation(env, np.array([LEFT]))[0] == pytest.approx(1.0)  # v of "always left"
    assert dp.policy_evaluation(env, np.array([RIGHT]))[0] == 0.0
    runs = []
    for _ in range(2):
        e = OneStateEnv()
        e.reset(seed=7)
        runs.append([e.step(LEFT)[1:3] for _ in range(30)])
    assert runs[0] == runs[1]  # seeded through super().reset(seed=...)
    with pytest.raises(ValueError, match="0 = left, 1 = right"):
        env.step(2)
    with pytest.raises(ValueError, match="render_mode"):
        OneStateEnv(render_mode="human")


def test_one_state_episodes_follow_the_model():
    weights, returns = figure_5_4.one_state_episodes(np.random.default_rng(0), 400_000)
    assert np.mean(returns) == pytest.approx(1 / 11, abs=0.003)  # P(the episode ends by going left)
    assert np.all((weights > 0) == (returns == 1.0))  # only the target's episodes count, and all end with +1
    lengths = np.log2(weights[weights > 0])
    assert lengths.min() == 1 and lengths.mean() == pytest.approx(1 / 0.55, abs=0.05)  # geometric, p = 0.55


def test_figure_5_4_weighted_is_exactly_1_and_ordinary_does_not_settle(numbers_5_4):
    counts, weighted = numbers_5_4["episodes"], numbers_5_4["weighted"]
    assert counts[-1] == 1_000_000 and weighted.shape == (10, counts.size)
    for run in range(10):
        after = counts >= numbers_5_4["first_positive"][run]
        assert np.all(weighted[run, after] == 1.0)  # exactly, from the first episode that counts
        assert np.all(np.isnan(weighted[run, ~after]))  # no estimate before it
    assert np.all(numbers_5_4["final_weighted"] == 1.0)
    off = np.abs(numbers_5_4["final_ordinary"] - 1.0)
    assert np.count_nonzero(off > 0.01) >= 8 and off.max() > 0.1


def test_monte_carlo_prediction_on_the_one_state_env():
    values = {}
    for estimator in ("weighted", "ordinary"):
        model = MonteCarloPrediction(
            np.array([LEFT]), DummyVecEnv([OneStateEnv] * 8), behaviour_policy="uniform", importance_sampling=estimator
        )
        model.set_random_seed(0)
        model.learn(8_000)  # about 4,400 episodes
        assert model.visit_counts[0] > 4_000
        values[estimator] = model.values[0]
    assert values["weighted"] == 1.0
    assert values["ordinary"] != 1.0


# ------------------------------------------------------------------------------------------------ the PNGs
def test_each_figure_is_drawn(tmp_path, numbers_5_1, numbers_5_2, numbers_5_3, numbers_5_4):
    paths = [
        figure_5_1.plot(numbers_5_1, tmp_path),
        figure_5_2.plot(numbers_5_2, tmp_path),
        figure_5_3.plot(numbers_5_3, tmp_path),
        figure_5_4.plot(numbers_5_4, tmp_path),
    ]
    for number, path in zip(("5_1", "5_2", "5_3", "5_4"), paths, strict=True):
        assert path == tmp_path / f"figure_{number}.png"
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 10_000


def test_a_script_runs_as_a_file_and_writes_to_the_folder_given(tmp_path):
    script = ROOT / "examples" / "sutton_barto" / "figure_5_4.py"
    # as `python SCRIPT ...` in tmp_path (a forked child that starts as that process would: see doc_shell.py)
    code, out, err = run_command(
        ["python", str(script), str(tmp_path / "out"), "--episodes", "20000"], folder=str(tmp_path)
    )
    assert code == 0, err
    assert "ordinary estimates after 20,000 episodes" in out
    assert (tmp_path / "out" / "figure_5_4.png").is_file()
