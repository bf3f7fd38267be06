"""`OffPolicyMonteCarloControl` from the command line: train, show, evaluate, compare, and what is refused."""

import numpy as np
import pytest

from sb3_mc import MonteCarloControl, OffPolicyMonteCarloControl
from sb3_mc.cli import main
from sb3_mc.cli.compare.report import read_rows

OPTIMAL_4X3 = [1, 1, 1, 0, 0, 0, 3, 3, 3]  # greedy actions of the free cells 0, 1, 2, 4, 6, 8, 9, 10, 11
FREE = [0, 1, 2, 4, 6, 8, 9, 10, 11]


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> str:
    path = str(tmp_path_factory.mktemp("off_cli") / "off")
    args = ["train", "--env", "GridWorld4x3-v0", "--algo", "mc-off-policy", "--n-envs", "64", "--seed", "0"]
    assert main([*args, "--timesteps", "600000", "--save", path, "--no-progress"]) == 0
    return path


def test_train_saves_an_off_policy_model_that_is_optimal(trained):
    model = OffPolicyMonteCarloControl.load(trained)
    assert model.env_id == "GridWorld4x3-v0" and model.behaviour == "epsilon_greedy"
    assert list(model.greedy_policy[FREE]) == OPTIMAL_4X3
    assert np.all(model.cumulative_weights >= 0)


def test_show_and_evaluate_read_the_off_policy_model(trained, capsys):
    assert main(["show", trained]) == 0
    out = capsys.readouterr().out
    assert "> > > *" in out and "9 of 9 free cells" in out
    assert main(["evaluate", trained, "--episodes", "200", "--seed", "0"]) == 0
    line = capsys.readouterr().out.splitlines()[0]
    prefix, suffix = "GridWorld4x3-v0: mean return ", " over 200 episodes"
    assert line.startswith(prefix) and line.endswith(suffix), line
    mean, std = line.removeprefix(prefix).removesuffix(suffix).split(" +/- ")
    assert len(mean.split(".")[1]) == len(std.split(".")[1]) == 4, line  # four decimals each
    # The optimal policy's exact value from the start (2, 0) is 0.7453 (policy evaluation at gamma 1; the returns
    # evaluate averages are undiscounted); 200 returns of spread below 0.5 put the mean within 0.1 of it.
    assert abs(float(mean) - 0.7453) < 0.1 and 0 < float(std) < 0.5, line


def test_the_off_policy_file_is_not_taken_for_an_on_policy_one(trained):
    with pytest.raises(ValueError, match="holds an OffPolicyMonteCarloControl, not a MonteCarloControl"):
        MonteCarloControl.load(trained)


def test_a_uniform_behaviour_from_the_command_line(tmp_path):
    path = tmp_path / "uniform"
    args = ["train", "--env", "GridWorld4x3-v0", "--algo", "mc-off-policy", "--behaviour", "uniform"]
    assert main([*args, "--timesteps", "20000", "--save", str(path), "--no-progress", "--seed", "1"]) == 0
    assert OffPolicyMonteCarloControl.load(path).behaviour == "uniform"


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--algo", "mc", "--behaviour", "uniform"], "--behaviour is for --algo mc-off-policy"),
        (["--algo", "mc-off-policy", "--alpha", "0.1"], "--alpha is not for --algo mc-off-policy"),
        (["--algo", "mc-off-policy", "--policy", "random"], "--policy is for --algo mc-prediction"),
        (["--algo", "mc-off-policy", "--behaviour", "uniform", "--epsilon", "0.2"], "epsilon"),
        (["--algo", "mc-off-policy", "--epsilon", "0"], "epsilon"),
    ],
)
def test_contradictions_are_one_line_errors(extra, message, capsys):
    assert main(["train", "--env", "GridWorld4x3-v0", "--timesteps", "100", "--no-progress", *extra]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and message in err


def test_compare_runs_both_monte_carlo_algorithms(tmp_path, capsys):
    out = tmp_path / "cmp"
    args = ["compare", "--env", "GridWorld4x3-v0", "--algos", "mc", "mc-off-policy", "--seeds", "2"]
    args += ["--timesteps", "100000", "--eval-episodes", "20", "--workers", "1", "--no-progress", "--out", str(out)]
    assert main(args) == 0
    rows = read_rows(out / "runs.csv")
    assert {row["algo"] for row in rows} == {"mc", "mc-off-policy"}
    last = [row for row in rows if row["algo"] == "mc-off-policy" and row["timesteps"] >= 100_000]
    assert len(last) == 2 and all(row["optimal_value"] - row["policy_value"] < 0.05 for row in last)
    assert "mc-off-policy" in (out / "summary.md").read_text()
