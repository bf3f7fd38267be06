"""`sb3-mc compare --algos` beyond mc, ppo and dqn: SB3's and sb3-contrib's algorithms by name, module:Class
algorithms (imported in the workers too), their config sections, and the one-line refusals."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import numpy as np
import pytest
from cli_helpers import FOREIGN_ENV, one_error_line, run_cli

from sb3_mc.cli.compare.algorithms import ALGOS, KNOWN, algorithm
from sb3_mc.cli.compare.cli import build_parser, main, run_compare_command
from sb3_mc.cli.compare.evaluation import Evaluator
from sb3_mc.cli.compare.report import read_rows
from sb3_mc.cli.compare.runs import RunSpec, make_model, make_training_env, run_one
from sb3_mc.cli.shared import CliError
from sb3_mc.compare import DEFAULT_CONFIG

ENV = "GridWorld4x3-v0"
DOCS = Path(__file__).resolve().parents[1] / "docs"
# 1 seed, 2,000 steps, a checkpoint every 1,000: 2 rows per run
SMALL = ["--env", ENV, "--seeds", "1", "--timesteps", "2000", "--eval-every", "1000", "--eval-episodes", "10"]
FITS = "mc, mc-off-policy, ppo, dqn, a2c, qrdqn, trpo, ars, recurrentppo (or a module:Class that acts in it)"
needs_contrib = pytest.mark.skipif(
    importlib.util.find_spec("sb3_contrib") is None,
    reason="sb3-contrib is not installed: pip install 'sb3-mc[contrib]'",
)


def compare(out: Path, *extra: str) -> int:
    args = build_parser().parse_args([*extra, "--out", str(out), "--no-progress"])
    return run_compare_command(args)


def without(rows: list[dict], *keys: str) -> list[dict]:
    return [{k: v for k, v in row.items() if k not in keys} for row in rows]


def by_algo(rows: list[dict]) -> dict[str, list[dict]]:
    found: dict[str, list[dict]] = {}
    for row in rows:
        found.setdefault(row["algo"], []).append(row)
    return found


# --------------------------------------------------------------------------------------- named algorithms
@pytest.fixture(scope="module")
def deep_run(tmp_path_factory):
    """a2c (its n_steps set by the config), qrdqn, trpo, ars and stable_baselines3:A2C with a2c's settings."""
    out = tmp_path_factory.mktemp("compare_algorithms")
    config = out.parent / "algorithms.yaml"
    config.write_text('a2c:\n  n_steps: 7\n"stable_baselines3:A2C":\n  n_envs: 8\n  ent_coef: 0.0\n  n_steps: 7\n')
    algos = ["a2c", "QRDQN", "trpo", "ars", "stable_baselines3:A2C"]
    code = compare(out, *SMALL, "--algos", *algos, "--config", str(config), "--workers", "1")
    return out, code


@needs_contrib
def test_sb3_and_sb3_contrib_algorithms_run_and_give_their_rows(deep_run):
    out, code = deep_run
    assert code == 0
    rows = by_algo(read_rows(out / "runs.csv"))
    assert list(rows) == ["a2c", "qrdqn", "trpo", "ars", "stable_baselines3:A2C"]  # --algos order, names lower case
    # the last row is where learn stopped: a2c collects 8 x 7 steps between updates (n_steps 7 from the config),
    # qrdqn 256, trpo 2 x 512, ars whole episodes
    steps = {algo: [row["timesteps"] for row in algo_rows] for algo, algo_rows in rows.items()}
    assert steps == {
        "a2c": [1000, 2016],
        "qrdqn": [1000, 2048],
        "trpo": [1000, 2048],
        "ars": [1000, 2021],
        "stable_baselines3:A2C": [1000, 2016],
    }
    for algo_rows in rows.values():
        for row in algo_rows:
            assert row["optimal_value"] == pytest.approx(0.7404, abs=1e-4)
            assert row["policy_value"] <= row["optimal_value"] + 1e-12
    summary = (out / "summary.md").read_text()
    assert "| qrdqn | 1/1 |" in summary and "| stable_baselines3:A2C | 1/1 |" in summary


@needs_contrib
def test_a_module_colon_class_algorithm_is_the_class_it_names(deep_run):
    """stable_baselines3:A2C with a2c's settings gives a2c's rows, to the last digit."""
    out, _ = deep_run
    rows = by_algo(read_rows(out / "runs.csv"))
    assert without(rows["stable_baselines3:A2C"], "algo", "wall_time_s") == without(rows["a2c"], "algo", "wall_time_s")


@needs_contrib
def test_the_config_section_of_a2c_reaches_its_constructor(deep_run, tmp_path):
    out, _ = deep_run
    record = json.loads((out / "settings.json").read_text())
    assert record["config"]["a2c"] == {"n_envs": 8, "ent_coef": 0.0, "n_steps": 7}
    assert record["config"]["qrdqn"] == DEFAULT_CONFIG["qrdqn"]  # QR-DQN adds its optimizer to a copy only
    spec = RunSpec("a2c", 0, ENV, {}, 2000, 1000, 10, 0.999, settings=record["config"]["a2c"])
    env = make_training_env(spec)
    model = make_model(spec, env)
    env.close()
    assert (model.n_steps, model.n_envs, model.ent_coef, model.gamma) == (7, 8, 0.0, 0.999)
    # the worker's rows are those of the same spec run here
    again = run_one(spec)
    assert again.error is None
    assert without(again.rows, "wall_time_s") == without(by_algo(read_rows(out / "runs.csv"))["a2c"], "wall_time_s")


def test_ars_gets_no_gamma_and_recurrentppo_its_lstm_policy():
    """The facts: ARS's constructor takes no gamma (it maximises undiscounted returns), RecurrentPPO is built with
    MlpLstmPolicy, ARS with RL Zoo's LinearPolicy; the continuous-action algorithms act in Box spaces only."""
    assert algorithm("ars").policy == "LinearPolicy" and algorithm("RecurrentPPO").policy == "MlpLstmPolicy"
    assert [name for name in ALGOS if KNOWN[name].action_spaces == ("Box",)] == ["sac", "td3", "ddpg", "tqc", "crossq"]
    assert DEFAULT_CONFIG["a2c"] == {"n_envs": 8, "ent_coef": 0.0}  # RL Zoo's CartPole-v1 entry


def test_every_algorithm_of_docs_compare_4x3_ran_with_the_defaults_of_today():
    record = json.loads((DOCS / "compare_4x3" / "settings.json").read_text())
    for algo in record["algos"]:
        assert DEFAULT_CONFIG[algo] == record["config"][algo], algo
    assert list(DEFAULT_CONFIG)[:5] == ["gamma", "mc", "mc-off-policy", "ppo", "dqn"]


# ------------------------------------------------------------------------------------ module:Class in workers
def test_a_module_colon_class_algorithm_runs_in_spawned_workers_with_its_config(tmp_path):
    """custom_algorithm:FixedActionAlgorithm is importable only with tests/ on PYTHONPATH; two workers run its
    two seeds, and its config section's `action` reaches the constructor: every checkpoint's greedy policy is
    "always RIGHT", whose exact value the evaluator gives."""
    name = "custom_algorithm:FixedActionAlgorithm"
    config = tmp_path / "custom.yaml"
    config.write_text(f'"{name}":\n  n_envs: 2\n  action: 1\n')
    budget = ["--seeds", "2", "--timesteps", "1000", "--eval-every", "500", "--eval-episodes", "4", "--workers", "2"]
    command = ["compare", "--env", ENV, "--algos", name, *budget]
    command += ["--config", str(config), "--out", str(tmp_path / "out"), "--no-progress"]
    result = run_cli(*command, env=FOREIGN_ENV)  # a fresh python with tests/ on PYTHONPATH (see cli_helpers)
    assert result.returncode == 0, result.stderr
    rows = read_rows(tmp_path / "out" / "runs.csv")
    evaluator = Evaluator(ENV, {}, 0.999, 4, 0)
    right = np.ones(evaluator.n_states, dtype=np.int64)
    value = evaluator.policy_value(right)
    _, _, fraction = evaluator.model_metrics(right)
    evaluator.close()
    assert [(row["algo"], row["seed"], row["timesteps"]) for row in rows] == [
        (name, 0, 500),
        (name, 0, 1000),
        (name, 1, 500),
        (name, 1, 1000),
    ]
    assert all(row["policy_value"] == value and row["optimal_action_fraction"] == fraction for row in rows)
    assert json.loads((tmp_path / "out" / "settings.json").read_text())["config"] == {name: {"n_envs": 2, "action": 1}}


# ----------------------------------------------------------------------------------------------- refusals
def refusal(capsys, tmp_path: Path, *algos: str, config: str | None = None) -> str:
    """The one line that `compare --algos ALGOS` answers with exit code 2, having written nothing."""
    out = tmp_path / "out"
    extra = []
    if config is not None:
        (tmp_path / "config.yaml").write_text(config)
        extra = ["--config", str(tmp_path / "config.yaml")]
    code = main(["--env", ENV, "--timesteps", "100", "--algos", *algos, *extra, "--out", str(out), "--no-progress"])
    captured = capsys.readouterr()
    lines = [line for line in captured.err.splitlines() if line.strip()]
    assert code == 2 and len(lines) == 1 and captured.out == "", captured.err
    assert not out.exists()
    prefix = "sb3-mc compare: error: "
    assert lines[0].startswith(prefix)
    return lines[0][len(prefix) :]


@needs_contrib
@pytest.mark.parametrize("algo", ["sac", "td3", "ddpg", "tqc", "crossq"])
def test_a_continuous_action_algorithm_on_discrete_actions_is_refused(algo, capsys, tmp_path):
    assert refusal(capsys, tmp_path, "mc", algo) == (
        f"{algo} cannot run on {ENV}: it needs a Box action space (continuous actions), and {ENV}'s action space "
        f"is Discrete(4); algorithms that fit: {FITS}"
    )


def test_the_refusal_in_a_real_process(tmp_path):
    result = run_cli("compare", "--env", ENV, "--timesteps", "100", "--algos", "SAC", "--out", str(tmp_path / "o"))
    assert one_error_line(result) == (
        f"sb3-mc compare: error: sac cannot run on {ENV}: it needs a Box action space (continuous actions), and "
        f"{ENV}'s action space is Discrete(4); algorithms that fit: {FITS}"
    )
    assert not (tmp_path / "o").exists()


@needs_contrib
def test_maskableppo_is_refused_with_the_reason(capsys, tmp_path):
    assert refusal(capsys, tmp_path, "maskableppo") == (
        "maskableppo is not supported by compare: MaskablePPO learns from the action masks of an env with an "
        "action_masks() method (or sb3-contrib's ActionMasker wrapper; sb3-contrib gives no all-valid default), and "
        "compare judges one greedy action per state without masks; on an env where every action is valid it is ppo"
    )


@pytest.mark.parametrize(
    ("algos", "line"),
    [
        (
            ["mc", "sarsa"],
            "unknown algorithm 'sarsa': choose from mc, mc-off-policy, ppo, dqn, a2c, sac, td3, ddpg, qrdqn, trpo, "
            "ars, recurrentppo, maskableppo, tqc, crossq, or give a BaseAlgorithm subclass as module:Class",
        ),
        (
            ["no_such_module:Algo"],
            "algorithm 'no_such_module:Algo': cannot import its module 'no_such_module' (ModuleNotFoundError: No "
            "module named 'no_such_module'); the module must be importable here and in every worker (put its folder "
            "on PYTHONPATH)",
        ),
        (
            ["collections:OrderedDict"],
            "algorithm 'collections:OrderedDict' is not a subclass of stable_baselines3's BaseAlgorithm; a "
            "module:Class algorithm must be one",
        ),
        (
            ["stable_baselines3:Nope"],
            "algorithm 'stable_baselines3:Nope': module 'stable_baselines3' has no attribute 'Nope'",
        ),
        (
            ["a:b:c"],
            "algorithm 'a:b:c': give a BaseAlgorithm subclass as module:Class (for example stable_baselines3:A2C)",
        ),
    ],
)
def test_unknown_and_unusable_algorithms_are_refused(algos, line, capsys, tmp_path):
    assert refusal(capsys, tmp_path, *algos) == line


def test_an_sb3_contrib_algorithm_without_sb3_contrib_says_what_to_install(monkeypatch, capsys, tmp_path):
    monkeypatch.setitem(sys.modules, "sb3_contrib", None)  # `import sb3_contrib` raises ImportError
    assert refusal(capsys, tmp_path, "mc", "qrdqn") == (
        "qrdqn is sb3-contrib's QRDQN, and sb3-contrib is not installed: pip install 'sb3-mc[contrib]'"
    )


@pytest.mark.parametrize(
    ("config", "line"),
    [
        ("a2c:\n  n_envs: 0\n", "config a2c.n_envs must be a positive integer, got 0"),
        ("a2c:\n  seed: 3\n", "config a2c.seed is not allowed: seeds come from --seeds"),
        (
            "a2c:\n  policy: CnnPolicy\n",
            "config a2c.policy is not allowed: the policy is fixed (TabularPolicy for mc, LinearPolicy for ars, "
            "MlpLstmPolicy for recurrentppo, MlpPolicy for the other deep algorithms)",
        ),
        ('"stable_baselines3:A2C": [1]\n', "section 'stable_baselines3:A2C' must be a mapping of settings, got [1]"),
    ],
)
def test_the_config_section_of_a_new_algorithm_is_checked(config, line, capsys, tmp_path):
    assert refusal(capsys, tmp_path, "a2c", "stable_baselines3:A2C", config=config).endswith(line)


def test_an_unknown_config_section_names_what_is_allowed(tmp_path):
    (tmp_path / "c.yaml").write_text("sarsa: {}\n")
    with pytest.raises(CliError, match=r"unknown keys \['sarsa'\]; allowed: gamma, mc, .*, crossq or a module:Class"):
        compare(tmp_path / "out", "--env", ENV, "--timesteps", "100", "--config", str(tmp_path / "c.yaml"))
