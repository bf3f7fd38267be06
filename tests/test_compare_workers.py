"""`sb3-mc compare` with worker processes: a worker that dies (SIGKILL, as the out-of-memory killer sends) costs
at most the run it held. The pool is rebuilt, the other runs go on, the dead worker's run is retried once and
reported failed only if its worker dies again."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from dying_env_package import DYING_SEED
from test_compare import ENV, FOREIGN_ENV, compare, same_rows
from test_compare_reruns import data_rows, live_processes, session_processes

from sb3_mc.cli.compare.report import read_rows

pytestmark = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads the processes from /proc")

# mc on one Gymnasium env (a DummyVecEnv; see ONE_ENV): half a second a run, long enough to be killed in one
BUDGET = ["--timesteps", "20000", "--eval-every", "10000", "--eval-episodes", "2"]
RETRY_LINE = re.compile(r"^(\w[\w-]*) seed (\d+): its worker process died \(killed by SIGKILL\); running it again$")


def worker_processes(parent: int) -> list[int]:
    """The pool's worker processes of a compare process: the children of its fork server (its child)."""
    processes = list(live_processes())
    servers = {pid for pid, fields, command in processes if int(fields[1]) == parent and b"forkserver" in command}
    return [pid for pid, fields, _ in processes if int(fields[1]) in servers]


def run_keys(rows: list[dict]) -> dict[tuple[str, int], list[int]]:
    """(algo, seed) -> the timesteps of its rows, in order."""
    keys: dict[tuple[str, int], list[int]] = {}
    for row in rows:
        keys.setdefault((row["algo"], row["seed"]), []).append(row["timesteps"])
    return keys


def test_a_worker_killed_mid_run_costs_nothing_the_run_is_retried(tmp_path):
    config = tmp_path / "one_env.yaml"
    config.write_text("mc:\n  n_envs: 1\n")
    out = tmp_path / "out"
    command = [sys.executable, "-m", "sb3_mc", "compare", "--env", ENV, "--algos", "mc", "--seeds", "4"]
    process = subprocess.Popen(
        [*command, *BUDGET, "--config", str(config), "--workers", "2", "--out", str(out), "--no-progress"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        start_new_session=True,
    )
    try:
        # the runs go seeds 0 and 1, then 2 and 3: once two runs are written, both workers are in one of the others
        deadline = time.monotonic() + 180
        while data_rows(out / "runs.csv") < 4 and process.poll() is None and time.monotonic() < deadline:
            time.sleep(0.02)
        assert data_rows(out / "runs.csv") == 4 and process.poll() is None, process.stderr.read().decode()
        workers = worker_processes(process.pid)
        assert len(workers) == 2
        os.kill(workers[0], signal.SIGKILL)
        stdout, stderr = process.communicate(timeout=300)
    finally:
        if session_processes(process.pid):
            os.killpg(process.pid, signal.SIGKILL)
        if process.poll() is None:
            process.communicate()
    err = stderr.decode()
    assert process.returncode == 0, err
    retried = [RETRY_LINE.match(line) for line in err.splitlines() if "its worker process died" in line]
    assert len(retried) == 1 and retried[0] is not None, err
    assert retried[0].group(1) == "mc" and "failed" not in err
    killed_seed = int(retried[0].group(2))
    assert killed_seed in (2, 3)

    rows = read_rows(out / "runs.csv")
    keys = run_keys(rows)
    assert sorted(keys) == [("mc", seed) for seed in range(4)]
    assert all(steps == [10000, 20000] for steps in keys.values())
    summary = (out / "summary.md").read_text()
    assert "| mc | 4/4 |" in summary and "## Errors" not in summary
    assert "## Errors" not in stdout.decode()

    # the retried run is whole and the very run: the rows of the same seed run in this process
    reference = tmp_path / "reference"
    only = ["--seeds", str(killed_seed + 1), "--config", str(config), "--workers", "1"]
    assert compare(reference, "--env", ENV, "--algos", "mc", *BUDGET, *only) == 0
    expected = [row for row in read_rows(reference / "runs.csv") if row["seed"] == killed_seed]
    assert same_rows([row for row in rows if row["seed"] == killed_seed], expected)


def test_a_run_whose_worker_dies_again_is_reported_failed_once_and_the_others_kept(tmp_path, capsys):
    """The env of dying_env_package kills its process at the first step of the run of seed DYING_SEED, each time."""
    config = tmp_path / "one_env.yaml"
    config.write_text("mc:\n  n_envs: 1\n")  # one env per run: the run of seed s has the env seeded with s
    out = tmp_path / "out"
    dying = ["--env", "DyingGridWorld4x3-v0", "--gym-packages", "dying_env_package", "--config", str(config)]
    budget = ["--timesteps", "400", "--eval-every", "200", "--eval-episodes", "2"]
    code = compare(out, *dying, "--algos", "mc", "--seeds", "4", *budget, "--workers", "2")
    err = capsys.readouterr().err
    assert code == 1, err
    death = "its worker process died (killed by SIGKILL), and again when the run was retried once (killed by SIGKILL)"
    assert err.count(f"mc seed {DYING_SEED}: its worker process died (killed by SIGKILL); running it again") == 1
    assert err.count(f"mc seed {DYING_SEED} failed: WorkerDied: {death}") == 1
    assert err.count("running it again") == 1 and err.count("failed") == 1

    keys = run_keys(read_rows(out / "runs.csv"))
    assert sorted(keys) == [("mc", seed) for seed in range(4) if seed != DYING_SEED]
    assert all(steps == [200, 400] for steps in keys.values())
    errors = (out / "summary.md").read_text().split("## Errors", 1)[1].strip().splitlines()
    assert errors == [f"- mc seed {DYING_SEED}: WorkerDied: {death}"]


def test_the_dying_env_is_a_plain_grid_world_for_other_seeds():
    """The stand-in dies only where the test wants it to: the other seeds step as the 4x3 world does."""
    import gymnasium as gym

    env, plain = gym.make("DyingGridWorld4x3-v0"), gym.make(ENV)
    assert env.reset(seed=DYING_SEED + 1) == plain.reset(seed=DYING_SEED + 1)
    for action in (0, 0, 1, 1, 1):
        assert env.step(action) == plain.step(action)
    result = subprocess.run(
        [
            sys.executable,
            "-c",
            "import gymnasium as gym, dying_env_package as d; "
            "env = gym.make('DyingGridWorld4x3-v0'); env.reset(seed=d.DYING_SEED); env.step(0); print('alive')",
        ],
        capture_output=True,
        text=True,
        timeout=120,
        env=FOREIGN_ENV,
    )
    assert result.returncode == -signal.SIGKILL and "alive" not in result.stdout
