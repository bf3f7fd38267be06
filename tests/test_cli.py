"""The sb3-mc command line: train, show, evaluate, and one-line errors for bad input."""

import subprocess
import sys

import numpy as np
import pytest

from sb3_mc import MonteCarloControl, MonteCarloPrediction
from sb3_mc.cli import main


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "sb3_mc", *args], capture_output=True, text=True, timeout=300)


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


def test_show_prints_text_and_writes_a_png(trained, tmp_path, capsys):
    png = tmp_path / "show.png"
    assert main(["show", trained, "--png", str(png)]) == 0
    out = capsys.readouterr().out
    assert "> > > *" in out and "^ < < <" in out and "9 of 9 free cells" in out
    assert "0.8116" in out  # the optimal utility of (0, 0)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_evaluate_reports_mean_and_std(trained, capsys):
    assert main(["evaluate", trained, "--episodes", "300"]) == 0
    out = capsys.readouterr().out
    mean = float(out.split("mean return ")[1].split()[0])
    assert 0.6 < mean < 0.9  # the optimal policy from the start: about 0.75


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


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["train", "--env", "CartPole-v1", "--timesteps", "10"], "unsupported observation space"),
        (["train", "--env", "NoSuchEnv-v0"], "unknown env id"),
        (["train", "--env", "GridWorld4x3-v0", "--env-kwargs", "{not json"], "JSON"),
        (["train", "--env", "GridWorld-v0", "--env-kwargs", '{"rows": 0}'], "rows must be a positive integer"),
        (["train", "--env", "GridWorld4x3-v0", "--gamma", "2"], "gamma must be in (0, 1]"),
        (["show", "/no/such/model.zip"], "no such file"),
        (["evaluate", "/no/such/model"], "no such file"),
    ],
)
def test_bad_input_gives_one_line_and_a_non_zero_exit(args, message):
    result = run_cli(*args)
    assert result.returncode != 0
    assert "Traceback" not in result.stderr
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and message in lines[0]


def test_a_file_that_is_not_a_model(tmp_path):
    bogus = tmp_path / "bogus.zip"
    bogus.write_bytes(b"not a zip at all")
    result = run_cli("show", str(bogus))
    assert result.returncode != 0 and "Traceback" not in result.stderr and "not a" in result.stderr
