"""`sb3-mc compare` (sb3_mc.compare): the one-hot wrapper, the metrics, the outputs, parallel runs, errors."""

from __future__ import annotations

import argparse
import csv
import math
import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from cli_helpers import run_cli
from gymnasium import spaces

import envs
from sb3_mc.cli.compare.cli import add_parser, build_parser, main, run_compare_command
from sb3_mc.cli.compare.report import CsvWriter, read_rows
from sb3_mc.cli.compare.runs import Evaluator, _resolve, merge_config
from sb3_mc.cli.shared import CliError
from sb3_mc.compare import COLUMNS, DEFAULT_CONFIG, OneHotEncoder, OneHotObservation, one_hot_space
from sb3_mc.dp import value_iteration

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
ENV = "GridWorld4x3-v0"
# mc ppo dqn on the 4x3 world, 1 seed, 2,000 steps, a checkpoint every 1,000: 2 rows per run
SMALL = ["--env", ENV, "--seeds", "1", "--timesteps", "2000", "--eval-every", "1000", "--eval-episodes", "10"]
WALL = "wall_time_s"
TESTS = Path(__file__).resolve().parent
# The tests folder on PYTHONPATH makes `foreign_env_package` (gym-classics2's envs) importable, not imported.
FOREIGN_ENV = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(TESTS), os.environ.get("PYTHONPATH")]))}


def compare(out: Path, *extra: str) -> int:
    args = build_parser().parse_args([*extra, "--out", str(out), "--no-progress"])
    return run_compare_command(args)


def without_wall_time(rows: list[dict]) -> list[dict]:
    return [{k: v for k, v in row.items() if k != WALL} for row in rows]


def same_rows(a: list[dict], b: list[dict]) -> bool:
    """Equal rows, NaN == NaN."""
    if len(a) != len(b):
        return False
    for x, y in zip(without_wall_time(a), without_wall_time(b), strict=True):
        for key in x:
            u, v = x[key], y[key]
            if isinstance(u, float) and math.isnan(u):
                if not (isinstance(v, float) and math.isnan(v)):
                    return False
            elif u != v:
                return False
    return True


@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    """The three algorithms, one seed each, on two worker processes."""
    out = tmp_path_factory.mktemp("compare_small")
    code = compare(out, *SMALL, "--algos", "mc", "ppo", "dqn", "--workers", "2")
    return out, code


# ----------------------------------------------------------------------------------------- one-hot
def test_one_hot_discrete_tuple_and_multidiscrete():
    assert one_hot_space(spaces.Discrete(5)) == spaces.Box(0.0, 1.0, (5,), np.float32)
    env = OneHotObservation(gym.make(ENV))
    obs, _ = env.reset(seed=0)
    assert env.observation_space.shape == (12,) and env.observation_space.dtype == np.float32
    assert obs.dtype == np.float32 and obs.sum() == 1.0 and obs[8] == 1.0  # the start (2, 0) is state 8
    obs, *_ = env.step(0)
    assert env.observation_space.contains(obs) and obs.sum() == 1.0

    shifted = OneHotEncoder(spaces.Discrete(3, start=-1))
    np.testing.assert_array_equal(shifted.encode(-1), [1, 0, 0])
    np.testing.assert_array_equal(shifted.encode(1), [0, 0, 1])

    blackjack = OneHotObservation(gym.make("Blackjack-v1"))
    assert blackjack.observation_space.shape == (32 + 11 + 2,)
    obs, _ = blackjack.reset(seed=0)
    raw = blackjack.unwrapped._get_obs()
    assert obs.sum() == 3.0 and obs[raw[0]] == 1 and obs[32 + raw[1]] == 1 and obs[43 + raw[2]] == 1

    multi = OneHotEncoder(spaces.MultiDiscrete([2, 3]))
    np.testing.assert_array_equal(multi.encode(np.array([1, 2])), [0, 1, 0, 0, 1])
    with pytest.raises(ValueError, match="outside"):
        multi.encode(np.array([2, 0]))
    with pytest.raises(ValueError, match="one-hot"):
        OneHotObservation(gym.make("CartPole-v1"))


# ----------------------------------------------------------------------------------------- metrics
def test_metrics_of_the_optimal_and_of_a_near_optimal_policy():
    evaluator = Evaluator(ENV, {}, gamma=0.999, eval_episodes=10, eval_seed=0)
    optimal = value_iteration(envs.GridWorldEnv(), gamma=0.999).policy
    value, best, fraction = evaluator.model_metrics(optimal)
    assert value == pytest.approx(best, abs=1e-12) and fraction == 1.0
    assert best == pytest.approx((0.6997 + 0.04) / 0.999, abs=1e-4)  # from R&N: U = R + gamma V at the start
    # (2, 2) UP instead of LEFT: a wrong action in a state the policy never visits from the start
    off_path = optimal.copy()
    off_path[10] = 0
    value, best, fraction = evaluator.model_metrics(off_path)
    assert value == pytest.approx(best, abs=1e-12) and fraction == pytest.approx(8 / 9)
    # (2, 0) RIGHT: on the path, a real loss
    on_path = optimal.copy()
    on_path[8] = 1
    value, best, fraction = evaluator.model_metrics(on_path)
    assert value < best - 1e-3 and fraction == pytest.approx(8 / 9)
    mean, std = evaluator.eval_returns(optimal)
    assert (mean, std) == evaluator.eval_returns(optimal)  # seeded: the same episodes at every checkpoint
    evaluator.close()
    # --env-kwargs '{"exploring_starts": true}' trains from random cells, but evaluates from the start, as
    # policy_value is computed: the same episodes as without it
    random_cells = Evaluator(ENV, {"exploring_starts": True}, gamma=0.999, eval_episodes=10, eval_seed=0)
    assert random_cells.eval_returns(optimal) == (mean, std)
    random_cells.close()

    lake = Evaluator("FrozenLake-v1", {}, gamma=0.99, eval_episodes=5, eval_seed=0)
    assert set(lake.states.tolist()) == {0, 1, 2, 3, 4, 6, 8, 9, 10, 13, 14}  # no holes (5, 7, 11, 12), no goal
    # at gamma = 1 walking into a wall ties with the best action: the optimum is the DP policy, not argmax Q*
    lake = Evaluator("FrozenLake-v1", {}, gamma=1.0, eval_episodes=5, eval_seed=0)
    assert lake.optimal_value == pytest.approx(14 / 17)  # 0.8235, the known undiscounted success rate
    value, best, _ = lake.model_metrics(lake.optimal_policy)
    assert value == pytest.approx(best, abs=1e-12)
    # Blackjack-v1 has no P, but its exact model does: values from Gymnasium's own deal and rules (sab=True)
    blackjack = Evaluator("Blackjack-v1", {}, gamma=1.0, eval_episodes=5, eval_seed=0)
    assert blackjack.has_model and blackjack.optimal_value == pytest.approx(-0.0431131, abs=1e-6)
    assert blackjack.states.size == 280  # the hands a player can hold
    stick_always = np.zeros(blackjack.n_states, dtype=np.int64)
    value, best, fraction = blackjack.model_metrics(stick_always)
    assert value < best - 0.1 and 0.2 < fraction < 0.6


def test_csv_rows_are_written_as_runs_finish(tmp_path):
    writer = CsvWriter(tmp_path / "runs.csv", ["mc", "ppo"])
    row = dict.fromkeys(COLUMNS, 0.5) | {"algo": "ppo", "seed": 1, "timesteps": 10, "policy_value": float("nan")}
    writer.add([row])
    on_disk = read_rows(tmp_path / "runs.csv")  # before finalize: already there
    assert len(on_disk) == 1 and math.isnan(on_disk[0]["policy_value"])
    writer.add([row | {"algo": "mc", "seed": 0}])
    writer.finalize()
    assert [r["algo"] for r in read_rows(tmp_path / "runs.csv")] == ["mc", "ppo"]


def test_config_merges_key_by_key():
    config = merge_config({"gamma": 1.0, "ppo": {"learning_rate": 1e-3, "ent_coef": None}})
    assert config["gamma"] == 1.0 and config["ppo"]["learning_rate"] == 1e-3
    assert "ent_coef" not in config["ppo"] and config["ppo"]["n_steps"] == DEFAULT_CONFIG["ppo"]["n_steps"]
    assert DEFAULT_CONFIG["ppo"]["ent_coef"] == 0.01  # the defaults are not modified
    schedule = _resolve("lin_1e-3")
    assert schedule(1.0) == pytest.approx(1e-3) and schedule(0.25) == pytest.approx(2.5e-4)
    assert _resolve("auto") == "auto"


# ------------------------------------------------------------------------------ the small comparison
def test_csv_schema_and_row_count(small_run):
    out, code = small_run
    assert code == 0
    with (out / "runs.csv").open(newline="") as file:
        header = next(csv.reader(file))
    assert tuple(header) == COLUMNS
    rows = read_rows(out / "runs.csv")
    assert len(rows) == 2 * 3  # 2 checkpoints x 3 runs
    for algo in ("mc", "ppo", "dqn"):
        steps = [r["timesteps"] for r in rows if r["algo"] == algo]
        assert len(steps) == 2 and 1000 <= steps[0] < 2000 <= steps[1]  # ppo ends its rollout: 2048


def test_values_are_in_range(small_run):
    out, _ = small_run
    for row in read_rows(out / "runs.csv"):
        assert row["policy_value"] <= row["optimal_value"] + 1e-9
        assert row["optimal_value"] == pytest.approx(0.7404, abs=1e-4)
        assert 0.0 <= row["optimal_action_fraction"] <= 1.0
        assert row[WALL] >= 0.0 and row["eval_return_std"] >= 0.0
        assert -40.0 - 1e-9 <= row["eval_return_mean"] <= 1.0  # 1000 steps of -0.04 at worst


def test_curves_png_and_summary(small_run):
    out, _ = small_run
    png = (out / "curves.png").read_bytes()
    assert png[:8] == PNG_SIGNATURE and len(png) > 10_000
    summary = (out / "summary.md").read_text()
    for algo in ("mc", "ppo", "dqn"):
        assert f"| {algo} |" in summary
    assert ENV in summary and "2,000" in summary and "gamma: 0.999" in summary and "Errors" not in summary


def test_reproducible_across_processes_and_in_process(small_run, tmp_path):
    out, _ = small_run
    first = read_rows(out / "runs.csv")
    assert compare(tmp_path / "again", *SMALL, "--algos", "mc", "ppo", "dqn", "--workers", "1") == 0
    second = read_rows(tmp_path / "again" / "runs.csv")
    assert same_rows(first, second)


def test_a_crashing_run_is_reported_and_the_others_kept(tmp_path, capsys):
    config = tmp_path / "bad.yaml"
    config.write_text("ppo:\n  n_epochs: 0\n")  # PPO takes it, and then fails in its first update
    out = tmp_path / "out"
    args = ["--env", ENV, "--algos", "mc", "ppo", "--seeds", "2", "--timesteps", "1000", "--eval-every", "500"]
    code = compare(out, *args, "--eval-episodes", "5", "--workers", "1", "--config", str(config))
    assert code == 1
    rows = read_rows(out / "runs.csv")
    assert len(rows) == 2 * 2 and {r["algo"] for r in rows} == {"mc"}
    summary = (out / "summary.md").read_text()
    errors = summary.split("## Errors", 1)[1]
    assert "ppo seed 0:" in errors and "ppo seed 1:" in errors and "Error" in errors
    assert "## Errors" in capsys.readouterr().out  # the summary is printed too


def test_model_less_env_leaves_the_value_columns_empty(tmp_path):
    # gym-classics2's walk has a model of its own kind, not Gymnasium's P: no exact values, the returns compare
    out = tmp_path / "walk"
    args = ["--env", "19Walk-v0", "--gym-packages", "foreign_env_package", "--algos", "mc", "--seeds", "1"]
    args += ["--timesteps", "400", "--eval-every", "200", "--eval-episodes", "10", "--workers", "1"]
    assert compare(out, *args) == 0
    with (out / "runs.csv").open(newline="") as file:
        raw = list(csv.DictReader(file))
    assert len(raw) == 2
    for row in raw:
        assert row["policy_value"] == row["optimal_value"] == row["optimal_action_fraction"] == ""
        assert -1.0 <= float(row["eval_return_mean"]) <= 1.0
    assert (out / "curves.png").read_bytes()[:8] == PNG_SIGNATURE
    assert "no model" in (out / "summary.md").read_text()


def test_blackjack_is_judged_exactly(tmp_path):
    out = tmp_path / "bj"
    args = ["--env", "Blackjack-v1", "--algos", "mc", "--seeds", "1", "--timesteps", "400", "--eval-every", "200"]
    assert compare(out, *args, "--eval-episodes", "10", "--workers", "1") == 0
    with (out / "runs.csv").open(newline="") as file:
        raw = list(csv.DictReader(file))
    assert len(raw) == 2
    for row in raw:
        assert float(row["optimal_value"]) == pytest.approx(-0.0431, abs=1e-3)  # gamma 0.999, Blackjack-v1's rules
        assert float(row["policy_value"]) <= float(row["optimal_value"]) + 1e-12
        assert 0.0 <= float(row["optimal_action_fraction"]) <= 1.0


# ------------------------------------------------------------------------------------------ bad input
@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--env", ENV, "--algos", "mc", "sarsa"], "unknown algorithm 'sarsa'"),
        (["--env", "CartPole-v1", "--algos", "mc"], "cannot compare on CartPole-v1"),
        (["--env", "NoSuchEnv-v0"], "unknown env id"),
        (["--env", ENV, "--env-kwargs", "[1]"], "JSON object"),
        (["--env", "NoSuchEnv-v0"], "pass --gym-packages MODULE, or give the id as MODULE:NoSuchEnv-v0"),
        (["--env", "no_such_module:Walk-v0"], "cannot import its module 'no_such_module'"),
        (["--env", "envs:NoSuchWorld-v0"], "importing 'envs' does not register 'NoSuchWorld-v0'"),
        (["--env", ENV, "--gym-packages", "no_such_module"], "cannot import gym package 'no_such_module'"),
        (["--env", "FrozenLake-v1", "--env-kwargs", '{"map_name": "nope"}'], "cannot make FrozenLake-v1 with"),
        (["--env", ENV, "--seeds", "5000"], r"15,000 runs \(algorithms x --seeds\) are too many"),
        (["--env", ENV, "--eval-every", "1000"], "--eval-every 1,000 is more than --timesteps 100"),
    ],
)
def test_bad_input_raises_cli_error(argv, message, tmp_path):
    with pytest.raises(CliError, match=message):
        compare(tmp_path, *argv, "--timesteps", "100")


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("sarsa: {}\n", "unknown keys"),
        ("gamma: 2\n", "gamma must be in"),
        ("ppo:\n  gamma: 0.9\n", "top level"),
        ("dqn:\n  n_envs: 0\n", "n_envs"),
        ("- 1\n", "must be a mapping"),
        ("ppo: [\n", "not valid YAML"),
        ("ppo: [1, 2]\n", "section 'ppo' must be a mapping"),
        ("ppo:\n  no_such_argument: 1\n", "config ppo: its settings are refused when the model is made"),
        ("dqn:\n  n_envs: 1000000\n", "config dqn.n_envs 1,000,000"),
    ],
)
def test_bad_config_raises_cli_error(text, message, tmp_path):
    config = tmp_path / "config.yaml"
    config.write_text(text)
    with pytest.raises(CliError, match=message):
        compare(tmp_path / "out", "--env", ENV, "--timesteps", "100", "--config", str(config))


def test_an_out_that_cannot_be_written_is_refused_and_nothing_is_created(tmp_path):
    (tmp_path / "file").write_text("a file")
    (tmp_path / "full" / "runs.csv").mkdir(parents=True)
    budget = ["--env", ENV, "--timesteps", "100"]
    with pytest.raises(CliError, match="--out .*file: it is a file, where a folder is needed"):
        compare(tmp_path / "file", *budget)
    with pytest.raises(CliError, match="file is a file, not a folder"):
        compare(tmp_path / "file" / "out", *budget)
    with pytest.raises(CliError, match="runs.csv is a folder, where a file is to be written"):
        compare(tmp_path / "full", *budget)
    with pytest.raises(CliError, match="cannot write in /proc"):
        compare(Path("/proc/sb3-mc/out"), *budget)
    config = tmp_path / "file"
    config.write_text("ppo:\n  no_such_argument: 1\n")
    with pytest.raises(CliError, match="config ppo: its settings are refused"):  # found after --out was checked
        compare(tmp_path / "new" / "out", *budget, "--config", str(config))
    assert sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*")) == ["file", "full", "full/runs.csv"]


def test_main_prints_one_line_and_add_parser_wires_the_subcommand(capsys, tmp_path):
    assert main(["--env", "CartPole-v1", "--timesteps", "10", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("sb3-mc compare: error: cannot compare on CartPole-v1")

    parser = argparse.ArgumentParser(prog="sb3-mc")
    add_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["compare", "--env", ENV, "--timesteps", "10", "--out", "x", "--algos", "mc"])
    assert args.func is run_compare_command and args.algos == ["mc"] and args.backend == "local"


# -------------------------------------------------------------------------------------- gym packages
def test_spawned_workers_import_the_gym_packages(tmp_path):
    """19Walk-v0 is known to the workers only because each run imports --gym-packages itself."""
    out = tmp_path / "walk"
    walk = ["--env", "19Walk-v0", "--gym-packages", "foreign_env_package"]  # no time limit: evaluations get one
    budget = ["--algos", "mc", "--seeds", "2", "--timesteps", "1000", "--eval-every", "500", "--eval-episodes", "2"]
    # a fresh `python -m sb3_mc compare` with the tests folder on PYTHONPATH (a forked child: see cli_helpers)
    result = run_cli("compare", *walk, *budget, "--workers", "2", "--out", str(out), "--no-progress", env=FOREIGN_ENV)
    assert result.returncode == 0, result.stderr
    rows = read_rows(out / "runs.csv")
    assert len(rows) == 2 * 2 and {r["seed"] for r in rows} == {0, 1}
    assert "gym packages: `foreign_env_package`" in (out / "summary.md").read_text()


def test_a_module_colon_id_in_a_run(tmp_path):
    out = tmp_path / "qualified"
    args = ["--env", f"envs:{ENV}", "--algos", "mc", "--seeds", "1", "--timesteps", "1000", "--eval-every", "500"]
    assert compare(out, *args, "--eval-episodes", "5", "--workers", "1") == 0
    rows = read_rows(out / "runs.csv")
    assert len(rows) == 2 and rows[0]["optimal_value"] == pytest.approx(0.7404, abs=1e-4)


def test_compare_does_not_import_the_sb3_mc_command_line():
    check = (
        "import sys; from sb3_mc.cli.compare.cli import main; "
        "code = main(['--env', 'NoSuchEnv-v0', '--timesteps', '10', '--out', 'x']); "
        "print(code, 'sb3_mc.cli.train' in sys.modules)"
    )
    result = subprocess.run([sys.executable, "-c", check], capture_output=True, text=True, timeout=300)
    assert result.stdout.split() == ["2", "False"], result.stderr
    assert result.stderr.startswith("sb3-mc compare: error: unknown env id 'NoSuchEnv-v0'")


# ----------------------------------------------------------------------------------------------- Ray
class FakeRay:
    """What `run_ray` asks of Ray, recorded: `init`'s arguments; tasks run here, at once."""

    def __init__(self):
        self.inits, self.options, self.shut = [], [], False

    def is_initialized(self):
        return False

    def init(self, **kwargs):
        self.inits.append(kwargs)

    def remote(self, **options):
        self.options.append(options)
        return lambda function: argparse.Namespace(remote=lambda spec: self._run(function, spec))

    def _run(self, function, spec):
        self.results = [*getattr(self, "results", []), function(spec)]
        return len(self.results) - 1  # a task's reference: where its result is

    def wait(self, pending, num_returns):
        return pending[:num_returns], pending[num_returns:]

    def get(self, reference):
        return self.results[reference]

    def shutdown(self):
        self.shut = True


def test_the_ray_backend_without_an_address_starts_its_own_local_ray_with_the_workers_cpus(tmp_path, monkeypatch):
    """The real Ray runs in tests/test_compare_ray_cluster.py (a two-node cluster); without --ray-address, compare
    asks Ray for a new local instance ("local": not a cluster that `ray start` runs on this machine) of --workers
    CPUs, spreads the tasks and shuts the instance down."""
    from sb3_mc.cli.compare import backends

    fake = FakeRay()
    monkeypatch.setattr(backends, "import_ray", lambda: fake)
    out = tmp_path / "ray"
    args = ["--env", ENV, "--algos", "mc", "--seeds", "2", "--timesteps", "500", "--eval-every", "250"]
    assert compare(out, *args, "--eval-episodes", "5", "--backend", "ray", "--workers", "3") == 0
    assert fake.inits == [{"address": "local", "include_dashboard": False, "log_to_driver": False, "num_cpus": 3}]
    assert fake.options == [{"num_cpus": 1, "max_retries": 0, "scheduling_strategy": "SPREAD"}] and fake.shut
    local = tmp_path / "local"
    assert compare(local, *args, "--eval-episodes", "5", "--workers", "1") == 0
    assert same_rows(read_rows(out / "runs.csv"), read_rows(local / "runs.csv"))
    assert "backend: ray, 3 workers" in (out / "summary.md").read_text()
