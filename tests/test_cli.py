"""The sb3-mc command line: train, show, evaluate, gym packages, unvisited states, one-line errors for bad input."""

import json
import re
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from cli_helpers import FOREIGN_ENV, one_error_line, run_cli

import envs
from sb3_mc import MonteCarloControl, MonteCarloPrediction, plots
from sb3_mc.blackjack_model import blackjack_tabular_model
from sb3_mc.cli import describe, main, make_train_env
from sb3_mc.cli.shared import CliError
from sb3_mc.dp import policy_evaluation, value_iteration

WALK = ["--epsilon", "0.1", "--no-exploring-starts", "--n-envs", "8", "--seed", "0", "--no-progress"]


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> str:
    path = str(tmp_path_factory.mktemp("cli") / "mc_4x3")
    code = main(
        ["train", "--env", "GridWorld4x3-v0", "--n-envs", "64", "--timesteps", "1500000", "--seed", "0"]
        + ["--save", path, "--no-progress"]
    )
    assert code == 0
    return path


def test_train_prints_the_policy_beside_the_optimum_and_saves(trained, capsys):
    model = MonteCarloControl.load(trained)
    assert model.env_id == "GridWorld4x3-v0"
    assert model.num_timesteps == 1_500_032  # the first multiple of 64 envs at or past 1.5M
    assert list(model.greedy_policy[[0, 1, 2, 4, 6, 8, 9, 10, 11]]) == [1, 1, 1, 0, 0, 0, 3, 3, 3]


def test_train_with_racing_starts_places_the_starts_of_a_dummy_vec_env(tmp_path):
    path = tmp_path / "racing"
    args = ["--env", "FrozenLake-v1", "--n-envs", "4", "--timesteps", "40000", "--gamma", "0.99", "--seed", "0"]
    assert main(["train", *args, "--start-rule", "racing", "--save", str(path), "--no-progress"]) == 0
    model = MonteCarloControl.load(path)
    assert model.start_rule == "racing"
    # no warning (pytest would raise it): the copies of the DummyVecEnv could be placed. About 2,900 episodes:
    # FrozenLake's 11 start cells x 4 actions x 150 make the warm-up 6,600, so the racing statistics, saved with
    # the model, hold every return so far
    assert model._racing.counts.sum() == model.visit_counts.sum() > 0


def test_show_prints_text_and_writes_a_png(trained, tmp_path, capsys):
    png = tmp_path / "show.png"
    assert main(["show", trained, "--png", str(png)]) == 0
    out = capsys.readouterr().out
    assert "> > > *" in out and "^ < < <" in out and "9 of 9 free cells" in out
    assert "0.8116" in out  # the optimal utility of (0, 0)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_prediction_of_the_random_policy_is_shown_beside_its_exact_values_and_evaluated_as_it_plays(
    tmp_path, capsys, monkeypatch
):
    path = tmp_path / "random"
    args = ["--env", "GridWorld4x3-v0", "--algo", "mc-prediction", "--policy", "random", "--timesteps", "200000"]
    # 16 envs: the 200,000 steps take a tenth of the time of one env's; mean errors 0.014-0.025 on seeds 0-3
    assert main(["train", *args, "--n-envs", "16", "--seed", "0", "--no-progress", "--save", str(path)]) == 0
    capsys.readouterr()
    drawn = []
    comparison = plots.save_grid_comparison
    monkeypatch.setattr(plots, "save_grid_comparison", lambda *a, **kw: drawn.append((a, kw)) or comparison(*a, **kw))
    assert main(["show", str(path), "--png", str(tmp_path / "random.png")]) == 0
    out = capsys.readouterr().out
    exact = policy_evaluation(envs.GridWorldEnv(), np.full((12, 4), 0.25), gamma=1.0)
    ((positional, keywords),) = drawn
    np.testing.assert_allclose(positional[3], exact)  # the right panel: the evaluated policy's exact values
    assert keywords["reference_title"] == "evaluated policy, exact (dynamic programming)"
    assert (tmp_path / "random.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "true utilities of the evaluated policy" in out and "optimal utilities" not in out
    assert f"{exact[0] - 0.04:.4f}" in out  # the utility U = R + V of (0, 0) under the equiprobable policy
    mean_error = float(out.split("visited states: mean ")[1].split(",")[0])
    assert mean_error < 0.05
    assert main(["evaluate", str(path), "--episodes", "1000", "--seed", "0"]) == 0
    mean = float(capsys.readouterr().out.split("mean return ")[1].split()[0])
    assert abs(mean - exact[8]) < 0.15  # the random policy played from the start (2, 0), not its most likely action


def test_a_blackjack_prediction_is_described_beside_the_exact_values_of_its_policy():
    vec = envs.BlackjackVecEnv(64, seed=0)  # sab=True, as Blackjack-v1 is registered
    model = MonteCarloPrediction(np.full((704, 2), 0.5), vec, seed=0).learn(600_000)  # hit or stick at random
    out = describe(model, gym.make("Blackjack-v1"), None)
    mean_error = float(out.split("280 visited states: mean ")[1].split(",")[0])  # against sb3_mc.blackjack_model
    assert mean_error < 0.04


def test_blackjack_prediction_of_the_optimal_policy_takes_it_from_sb3_mcs_model(tmp_path, capsys):
    path = tmp_path / "blackjack"
    args = ["--env", "Blackjack-v1", "--algo", "mc-prediction", "--policy", "optimal", "--timesteps", "20000"]
    assert main(["train", *args, "--n-envs", "16", "--seed", "0", "--no-progress", "--save", str(path)]) == 0
    model = MonteCarloPrediction.load(path)
    optimal = value_iteration(blackjack_tabular_model(), gamma=1.0).policy
    assert np.array_equal(model.target_policy, optimal)  # Blackjack-v1 has no model: sb3_mc.blackjack_model's
    assert "error against the exact values of the evaluated policy" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("kwargs", "sab", "natural"), [({}, True, False), ({"sab": False}, False, False), ({"natural": True}, True, True)]
)
def test_blackjack_trains_on_the_native_vec_env_with_the_rules_of_the_id(kwargs, sab, natural):
    vec = make_train_env("Blackjack-v1", kwargs, 4, 0, True)
    assert isinstance(vec, envs.BlackjackVecEnv) and vec.num_envs == 4 and vec.exploring_starts
    assert (vec.sab, vec.natural) == (sab, natural)  # Blackjack-v1 is registered with sab=True, natural=False
    assert type(make_train_env("Blackjack-v1", {"render_mode": None}, 2, 0, False)).__name__ == "DummyVecEnv"
    with pytest.raises(CliError, match="sab must be True or False, got 'yes'"):
        make_train_env("Blackjack-v1", {"sab": "yes"}, 4, 0, True)


def test_evaluate_reports_mean_and_std(trained, capsys):
    assert main(["evaluate", trained, "--episodes", "300"]) == 0
    out = capsys.readouterr().out
    mean = float(out.split("mean return ")[1].split()[0])
    assert 0.6 < mean < 0.9  # the optimal policy from the start: about 0.75
    assert "time limit" not in out


def test_python_dash_m_runs_the_same_command_line():
    result = run_cli("--help")
    assert result.returncode == 0 and "train" in result.stdout and "evaluate" in result.stdout


def test_prediction_and_log_dir(tmp_path, capsys):
    path = str(tmp_path / "pred")
    log = tmp_path / "log"
    code = main(
        ["train", "--env", "GridWorld4x3-v0", "--algo", "mc-prediction", "--policy", "optimal", "--n-envs", "16"]
        + ["--timesteps", "200000", "--seed", "1", "--save", path, "--no-progress", "--log-dir", str(log)]
        + ["--log-interval", "500"]
    )
    assert code == 0
    model = MonteCarloPrediction.load(path)
    free = [0, 1, 2, 4, 6, 8, 9, 10, 11]
    v_rn = np.array([0.8516, 0.9078, 0.9578, 0.8016, 0.7003, 0.7453, 0.6953, 0.6514, 0.4279])
    assert np.abs(model.values[free] - v_rn).max() < 0.05
    assert (log / "progress.csv").exists() and (log / "learning_curves.png").read_bytes()[:4] == b"\x89PNG"
    assert main(["evaluate", path, "--episodes", "50"]) == 0


def test_env_kwargs_and_other_envs(tmp_path, capsys):
    path = str(tmp_path / "frozen")
    assert (
        main(
            [
                "train",
                "--env",
                "FrozenLake-v1",
                "--n-envs",
                "4",
                "--timesteps",
                "20000",
                "--save",
                path,
                "--seed",
                "0",
                "--no-progress",
            ]
        )
        == 0
    )
    assert "state" in capsys.readouterr().out
    kwargs = '{"rows": 2, "cols": 3, "obstacles": [], "terminals": [[0, 2, 1.0]], "start": [1, 0]}'
    assert (
        main(
            [
                "train",
                "--env",
                "GridWorld-v0",
                "--env-kwargs",
                kwargs,
                "--n-envs",
                "8",
                "--timesteps",
                "20000",
                "--no-progress",
                "--seed",
                "0",
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    assert "> > *" in out


def test_log_dir_and_tensorboard_together_and_a_name_with_a_suffix(tmp_path, capsys):
    log, board, save = tmp_path / "log", tmp_path / "board", tmp_path / "model.v2"
    args = [
        "--n-envs",
        "4",
        "--timesteps",
        "3000",
        "--seed",
        "0",
        "--no-progress",
        "--log-interval",
        "20",
        "--save",
        str(save),
    ]
    assert main(["train", "--env", "GridWorld4x3-v0", *args, "--log-dir", str(log), "--tensorboard", str(board)]) == 0
    assert (log / "progress.csv").read_text().strip() and (log / "learning_curves.png").exists()
    assert list((board / "MonteCarloControl_1").glob("events.out.tfevents.*"))  # not dropped for --log-dir's logger
    assert save.is_file() and f"saved to {save}\n" in capsys.readouterr().out  # SB3 adds .zip only without a suffix


# --------------------------------------------------------------------------------------- gym packages
@pytest.fixture(scope="module")
def walk_model(tmp_path_factory) -> tuple[str, subprocess.CompletedProcess]:
    """gym-classics2's 19Walk-v0, trained in a fresh process that knows the env only through --gym-packages."""
    path = str(tmp_path_factory.mktemp("walk") / "walk19")
    result = run_cli(
        *["train", "--env", "19Walk-v0", "--gym-packages", "foreign_env_package", *WALK, "--timesteps", "100000"],
        *["--save", path],  # no time limit of its own: training cuts looping episodes, evaluation ends them too
        env=FOREIGN_ENV,
    )
    return path, result


def test_train_imports_the_gym_packages_and_records_them_on_the_model(walk_model):
    path, result = walk_model
    assert result.returncode == 0, result.stderr
    assert "training MonteCarloControl on 19Walk-v0 (8 envs)" in result.stdout
    model = MonteCarloControl.load(path)
    assert model.env_id == "19Walk-v0" and model.gym_packages == ["foreign_env_package"]


def test_show_and_evaluate_import_the_recorded_gym_packages_by_themselves(walk_model):
    path, _ = walk_model
    shown = run_cli("show", path, env=FOREIGN_ENV)
    assert shown.returncode == 0, shown.stderr
    rows = [line.split() for line in shown.stdout.splitlines() if re.match(r"^\d+\s+(\d+|\?)\s", line)]
    assert "MonteCarloControl on 19Walk-v0" in shown.stdout and [int(row[0]) for row in rows] == list(range(19))
    evaluated = run_cli("evaluate", path, "--episodes", "20", env=FOREIGN_ENV)
    assert evaluated.returncode == 0, evaluated.stderr
    assert float(evaluated.stdout.split("mean return ")[1].split()[0]) > 0.9  # right from the middle: +1


def test_a_recorded_gym_package_that_does_not_import_is_one_line(walk_model):
    path, _ = walk_model
    line = one_error_line(run_cli("show", path))  # without the tests folder on PYTHONPATH
    assert "cannot import gym package 'foreign_env_package'" in line and "recorded in" in line


def test_a_module_colon_id_needs_no_gym_packages(tmp_path):
    path = str(tmp_path / "walk19")
    env_id = "foreign_env_package:19Walk-v0"
    trained = run_cli(
        *["train", "--env", env_id, *WALK, "--timesteps", "20000", "--save", path],
        env=FOREIGN_ENV,
    )
    assert trained.returncode == 0, trained.stderr
    model = MonteCarloControl.load(path)
    assert model.env_id == env_id and model.gym_packages == []
    evaluated = run_cli("evaluate", path, "--episodes", "5", env=FOREIGN_ENV)
    assert evaluated.returncode == 0 and f"{env_id}: mean return" in evaluated.stdout, evaluated.stderr


def test_the_envs_module_id_is_still_a_grid_world(capsys):
    from envs import GridWorldVecEnv
    from sb3_mc.cli import make_train_env

    assert isinstance(make_train_env("envs:GridWorld4x3-v0", {}, 4, 0, True), GridWorldVecEnv)
    code = main(["train", "--env", "envs:GridWorld4x3-v0", "--n-envs", "16", "--timesteps", "20000", "--no-progress"])
    assert code == 0
    out = capsys.readouterr().out
    assert "on envs:GridWorld4x3-v0 (16 envs)" in out and "optimal policy (dynamic programming)" in out


# An open 3x3 grid, symmetric about the diagonal through its corners: in (1, 1) and (2, 0) moving up and moving
# right tie exactly, and dynamic programming's picture shows up.
OPEN_3X3 = '{"rows": 3, "cols": 3, "obstacles": [], "terminals": [[0, 2, 1.0]], "start": [2, 0]}'


def test_show_counts_either_action_of_a_tie_as_optimal(tmp_path, capsys):
    path = tmp_path / "open3"
    args = ["--env", "GridWorld-v0", "--env-kwargs", OPEN_3X3, "--n-envs", "8", "--timesteps", "20000"]
    assert main(["train", *args, "--seed", "0", "--no-progress", "--save", str(path)]) == 0
    model = MonteCarloControl.load(path)
    solution = value_iteration(envs.GridWorldEnv(**json.loads(OPEN_3X3)), gamma=1.0)
    assert list(solution.policy[[4, 6]]) == [0, 0]  # up, of the tie up / right
    model.policy.greedy[:] = solution.policy
    model.policy.greedy[[4, 6]] = 1  # right: the other action of each tie
    model.save(path)
    capsys.readouterr()
    assert main(["show", str(path)]) == 0
    out = capsys.readouterr().out
    assert "8 of 8 free cells take an optimal action." in out
    best = f"{solution.V[6]:.4f}"
    assert f"value of this policy from the env's start: {best} (optimal: {best}, dynamic programming)" in out


def test_evaluate_says_when_episodes_were_cut_by_the_time_limit(tmp_path, capsys):
    path = tmp_path / "walls"
    args = ["--env", "GridWorld-v0", "--env-kwargs", OPEN_3X3, "--n-envs", "8", "--timesteps", "20000"]
    assert main(["train", *args, "--seed", "0", "--no-progress", "--save", str(path)]) == 0
    model = MonteCarloControl.load(path)
    model.policy.greedy[[1, 5]] = [3, 2]  # left in (0, 1), down in (1, 2): no move, nor slip, reaches (0, 2)
    model.save(path)
    capsys.readouterr()
    assert main(["evaluate", str(path), "--episodes", "3"]) == 0
    out = capsys.readouterr().out
    assert re.search(r"3 of 3 episodes were cut by the time limit of \d+ steps before they ended", out)
    assert "the policy never reaches the end" in out


def test_evaluate_of_an_optimal_policy_cut_at_times_points_to_the_limit(tmp_path, capsys):
    # FrozenLake's optimal policy is slow (it walks into walls to stay off the holes): about one episode in ten
    # meets the 100-step limit. The mean is then below the exact value `show` prints, and evaluate says why.
    path = tmp_path / "lake"
    assert main(["train", "--env", "FrozenLake-v1", "--timesteps", "2000", "--no-progress", "--save", str(path)]) == 0
    model = MonteCarloControl.load(path)
    model.policy.greedy[:] = value_iteration(gym.make("FrozenLake-v1"), gamma=1.0).policy
    model.save(path)
    capsys.readouterr()
    assert main(["evaluate", str(path), "--episodes", "300"]) == 0
    out = capsys.readouterr().out
    cut = re.search(r"(\d+) of 300 episodes were cut by the time limit of 100 steps", out)
    assert cut and 0 < int(cut.group(1)) < 300
    assert "below the policy's exact value that `sb3-mc show` gives (computed without a time limit)" in out


@pytest.mark.parametrize(("cols", "policy_printed"), [(30, True), (60, False)])
def test_a_grid_too_wide_for_a_terminal_is_left_to_the_png(tmp_path, capsys, cols, policy_printed):
    kwargs = json.dumps({"rows": 2, "cols": cols, "obstacles": [], "terminals": [[0, cols - 1, 1.0]], "start": [1, 0]})
    path = tmp_path / "wide"
    args = ["--env", "GridWorld-v0", "--env-kwargs", kwargs, "--n-envs", "8", "--timesteps", "4000"]
    assert main(["train", *args, "--seed", "0", "--no-progress", "--save", str(path)]) == 0
    capsys.readouterr()
    assert main(["show", str(path)]) == 0
    out = capsys.readouterr().out
    assert max(len(line) for line in out.splitlines()) <= 200
    assert ("learned policy" in out) == policy_printed
    assert ("(the policy of this grid would print" in out) != policy_printed
    assert "(the utilities of this grid would print" in out
    assert "`sb3-mc show <model> --png <file>` draws it as a picture" in out
    assert f"of {2 * cols - 1} free cells take an optimal action." in out


# ---------------------------------------------------------------------------------- unvisited states
WALLED = '{"rows": 3, "cols": 3, "obstacles": [[0, 1], [1, 0]], "terminals": [[0, 2, 1.0]], "start": [2, 0]}'


def train_briefly(path: Path, *args: str) -> MonteCarloControl:
    assert main(["train", *args, "--no-exploring-starts", "--seed", "0", "--no-progress", "--save", str(path)]) == 0
    return MonteCarloControl.load(path)


def test_show_marks_a_free_cell_training_never_reached(tmp_path, capsys):
    path = tmp_path / "walled"
    train_briefly(path, "--env", "GridWorld-v0", "--env-kwargs", WALLED, "--n-envs", "8", "--timesteps", "20000")
    capsys.readouterr()
    assert main(["show", str(path)]) == 0
    out = capsys.readouterr().out
    picture = out.split("learned policy")[1].splitlines()[1:4]
    assert picture[0].split()[:3] == ["?", "#", "*"]  # (0, 0) is walled in by obstacles
    assert "?" not in " ".join(picture[1:])
    assert "1 of 6 free cells were never visited in training; their actions are guesses" in out
    assert main(["evaluate", str(path), "--episodes", "20"]) == 0
    assert "never visited" not in capsys.readouterr().out  # no episode from the start can reach (0, 0)


def test_evaluate_says_when_it_meets_states_never_visited(tmp_path, capsys):
    path = tmp_path / "untrained"
    model = train_briefly(path, "--env", "GridWorld4x3-v0", "--n-envs", "4", "--timesteps", "100")
    assert not model.visited.any()  # no episode has ended: every action is the random initial one
    out = capsys.readouterr().out
    assert "? ? ? *" in out and "9 of 9 free cells were never visited in training" in out
    with pytest.warns(UserWarning, match="never visited"):  # the model's own warning is not hidden
        assert main(["evaluate", str(path), "--episodes", "2"]) == 0
    out = capsys.readouterr().out
    assert re.search(r"the evaluation met \d+ states? never visited in training .*guesses", out)


def test_the_state_table_lists_every_reachable_state_and_marks_the_unvisited(tmp_path, capsys):
    path = tmp_path / "lake"
    model = train_briefly(path, "--env", "FrozenLake-v1", "--n-envs", "4", "--timesteps", "300")
    capsys.readouterr()
    assert main(["show", str(path)]) == 0
    out = capsys.readouterr().out
    reachable = [0, 1, 2, 3, 4, 6, 8, 9, 10, 13, 14]  # not the holes 5, 7, 11, 12, nor the goal 15
    never = [s for s in reachable if not model.visited[s]]
    assert never, "300 steps from the start should leave part of the lake unexplored"
    rows = {int(line.split()[0]): line.split()[1] for line in out.splitlines() if re.match(r"^\d+\s+(\d+|\?)\s", line)}
    assert sorted(rows) == reachable
    assert [s for s in reachable if rows[s] == "?"] == never
    assert f"{len(never)} of 11 states were never visited in training; their actions are guesses" in out


def test_the_blackjack_chart_marks_hands_never_visited(tmp_path, capsys):
    from sb3_mc.text import BLACKJACK_DEALER, BLACKJACK_SUMS, blackjack_index

    model = train_briefly(tmp_path / "bj", "--env", "Blackjack-v1", "--n-envs", "4", "--timesteps", "300")
    out = capsys.readouterr().out
    usable, plain = (block.split("\n\n")[0].splitlines()[1:] for block in out.split("usable ace\n")[1:3])
    for ace, rows in ((1, usable), (0, plain)):
        for total, row in zip(BLACKJACK_SUMS, rows, strict=True):
            marks = row.split()[1:]
            expected = [not model.visited[blackjack_index(total, d, ace)] for d in BLACKJACK_DEALER]
            assert [mark == "?" for mark in marks] == expected
    assert any("?" in row for row in usable + plain) and any("S" in row or "H" in row for row in usable + plain)
    assert re.search(r"\d+ of 280 states were never visited in training", out)


def test_show_into_a_closed_pipe_stops_without_an_error(trained):
    # `sb3-mc show model | head -1`: the reader goes away before show writes; no "Broken pipe" error line.
    process = subprocess.Popen(
        [sys.executable, "-m", "sb3_mc", "show", trained], stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    process.stdout.close()
    _, err = process.communicate(timeout=120)
    assert process.returncode == 1 and err == b""


def test_a_warning_of_the_command_is_one_line_and_cut_episodes_are_counted(tmp_path):
    command = ["train", "--env", "CliffWalking-v1", "--timesteps", "5000", "--no-progress", "--seed", "0"]
    result = run_cli(*command, "--no-cut-loops")
    assert result.returncode == 0, result.stderr
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("sb3-mc train: warning: MonteCarloControl: an episode has run 100")
    assert "--env-kwargs '{\"max_episode_steps\": N}'" in lines[0]  # what a command-line user can do
    assert re.search(
        r"5,000 steps, [\d,]+ episodes \([\d,]+ of them cut at 100 steps: the env has no time limit", result.stdout
    )
    assert "(1 env)" in result.stdout
    # by default the env's model says it is deterministic: its loops end where they close, before the cut
    result = run_cli(*command)
    assert result.returncode == 0 and result.stderr.strip() == "", result.stderr
    assert re.search(r"5,000 steps, [\d,]+ episodes \([\d,]+ of them greedy loops, ended where they", result.stdout)


def test_an_env_whose_spaces_do_not_start_at_zero_trains_shows_and_predicts_its_optimum(tmp_path):
    # OffsetWalk-v0: positions 10..14, actions 1 and 2, a model P in 0-based indices; the optimum walks right.
    package = ["--env", "OffsetWalk-v0", "--gym-packages", "offset_env_package", "--no-progress", "--seed", "0"]
    control = str(tmp_path / "walk")
    trained = run_cli("train", *package, "--timesteps", "5000", "--epsilon", "0.1", "--save", control, env=FOREIGN_ENV)
    assert trained.returncode == 0, trained.stderr
    assert "value of this policy from the env's start: 1.0000 (optimal: 1.0000" in trained.stdout
    shown = run_cli("show", control, env=FOREIGN_ENV)
    assert shown.returncode == 0, shown.stderr
    assert re.search(r"^12\s+2\s+1\.0000", shown.stdout, re.MULTILINE)  # action 2 (right), not its index 1
    predicted = run_cli(
        "train", *package, "--algo", "mc-prediction", "--policy", "optimal", "--timesteps", "5000", env=FOREIGN_ENV
    )
    assert predicted.returncode == 0, predicted.stderr
    # The optimum walks right as the env's action 2 (not its index 1, which is action 1: left), and it ends: at
    # gamma 1 walking left ties with right (both worth 1 in the end), and the lowest-index tie looped.
    assert re.search(r"over the 2 visited states: mean 0\.0000, largest 0\.0000", predicted.stdout)


def test_evaluate_of_a_discounted_model_says_its_mean_is_not_on_show_s_scale(tmp_path, capsys):
    path = str(tmp_path / "discounted")
    assert (
        main(
            [
                "train",
                "--env",
                "GridWorld4x3-v0",
                "--gamma",
                "0.9",
                "--timesteps",
                "20000",
                "--no-progress",
                "--seed",
                "0",
                "--save",
                path,
            ]
        )
        == 0
    )
    capsys.readouterr()
    assert main(["evaluate", path, "--episodes", "20"]) == 0
    out = capsys.readouterr().out
    assert "the mean is of undiscounted returns; the values `sb3-mc show` gives are discounted at gamma=0.9" in out


class EndlessReward(gym.Env):
    """Staying in state 0 pays +1 a step and never ends (action 0); action 1 ends the episode: no finite optimum at
    gamma 1, so dynamic programming has nothing to compare with."""

    observation_space, action_space = gym.spaces.Discrete(2), gym.spaces.Discrete(2)
    P = {
        0: {0: [(1.0, 0, 1.0, False)], 1: [(1.0, 1, 0.0, True)]},
        1: {0: [(1.0, 1, 0.0, True)], 1: [(1.0, 1, 0.0, True)]},
    }

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.s = 0
        return 0, {}

    def step(self, action):
        _, self.s, reward, terminated = self.P[self.s][int(action)][0]
        return self.s, reward, terminated, False, {}


def test_train_says_why_there_is_no_optimum_beside_the_learned_values(tmp_path, capsys):
    if "SB3MCEndlessReward-v0" not in gym.registry:
        gym.register("SB3MCEndlessReward-v0", entry_point=EndlessReward, max_episode_steps=20)
    args = ["train", "--env", "SB3MCEndlessReward-v0", "--timesteps", "200", "--no-progress", "--seed", "0"]
    assert main(args) == 0
    captured = capsys.readouterr()
    assert "note: no exact optimum to compare with: RuntimeError: value iteration did not converge" in captured.err
    assert "--gamma below 1 always has one" in captured.err and "optimal" not in captured.out
