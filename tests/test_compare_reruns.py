"""`sb3-mc compare` never loses earlier results: a non-empty --out is refused unless --overwrite or --resume,
every file is replaced whole or not at all, and Ctrl-C with worker processes exits at once, leaving none behind."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import matplotlib.figure
import pytest
from test_compare import ENV, PNG_SIGNATURE, compare

from sb3_mc.cli.compare import backends
from sb3_mc.cli.compare.cli import main
from sb3_mc.cli.compare.report import read_rows
from sb3_mc.cli.shared import CliError

# mc on the 4x3 world, 200 steps, a checkpoint every 100: 2 rows per run, well under a second each
TINY = ["--env", ENV, "--algos", "mc", "--timesteps", "200", "--eval-every", "100", "--eval-episodes", "2"]
SERIAL = [*TINY, "--workers", "1"]
OUT_NAMES = ["curves.png", "profiles.png", "runs.csv", "settings.json", "summary.md"]
# Long enough to take minutes on two workers: mc's runs finish within seconds, ppo's take much longer.
LONG = ["--env", ENV, "--algos", "mc", "ppo", "--seeds", "3", "--timesteps", "60000", "--eval-every", "20000"]
EXIT_WITHIN_S = 8.0


def snapshot(folder: Path) -> dict[str, bytes]:
    """Every file of a folder and its bytes."""
    return {path.name: path.read_bytes() for path in sorted(folder.iterdir())}


def temporary_files(folder: Path) -> list[str]:
    return [path.name for path in folder.iterdir() if path.name.endswith(".tmp")]


@pytest.fixture
def counted_runs(monkeypatch) -> list[tuple[str, int]]:
    """The (algo, seed) of every run started in this process (--workers 1 runs them here)."""
    started: list[tuple[str, int]] = []
    real = backends.run_one

    def run_one(spec):
        started.append((spec.algo, spec.seed))
        return real(spec)

    monkeypatch.setattr(backends, "run_one", run_one)
    return started


@pytest.fixture
def earlier(tmp_path) -> Path:
    """An --out holding a finished comparison of mc over 2 seeds."""
    out = tmp_path / "out"
    assert compare(out, *SERIAL, "--seeds", "2") == 0
    assert len(read_rows(out / "runs.csv")) == 4
    return out


# ------------------------------------------------------------------------------------- non-empty --out
def test_a_rerun_into_a_non_empty_out_is_refused_and_changes_nothing(earlier, counted_runs, capsys):
    before = snapshot(earlier)
    held = "curves.png, profiles.png, runs.csv, settings.json and 1 more"
    with pytest.raises(CliError, match=rf"already holds {held}: add --resume"):
        compare(earlier, *SERIAL, "--seeds", "1")
    assert snapshot(earlier) == before and counted_runs == []
    capsys.readouterr()
    assert main([*SERIAL, "--seeds", "1", "--out", str(earlier), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--overwrite" in err[0] and "--resume" in err[0]
    assert snapshot(earlier) == before


def test_any_file_makes_out_non_empty_and_the_two_modes_exclude_each_other(tmp_path):
    out = tmp_path / "notes"
    out.mkdir()
    (out / "notes.txt").write_text("mine\n")
    with pytest.raises(CliError, match="already holds notes.txt"):
        compare(out, *SERIAL, "--seeds", "1")
    with pytest.raises(CliError, match="--overwrite and --resume exclude each other"):
        compare(out, *SERIAL, "--seeds", "1", "--overwrite", "--resume")
    assert snapshot(out) == {"notes.txt": b"mine\n"}


def test_overwrite_replaces_the_earlier_outputs(earlier, counted_runs):
    assert compare(earlier, *SERIAL, "--seeds", "1", "--overwrite") == 0
    assert counted_runs == [("mc", 0)]
    rows = read_rows(earlier / "runs.csv")
    assert len(rows) == 2 and {row["seed"] for row in rows} == {0}
    assert json.loads((earlier / "settings.json").read_text())["seeds"] == [0]
    assert "| mc | 1/1 |" in (earlier / "summary.md").read_text()
    assert sorted(path.name for path in earlier.iterdir()) == OUT_NAMES


# ---------------------------------------------------------------------------------------------- --resume
def test_resume_keeps_the_complete_runs_and_adds_the_new_seeds(earlier, counted_runs):
    before = read_rows(earlier / "runs.csv")
    assert compare(earlier, *SERIAL, "--seeds", "3", "--resume") == 0
    assert counted_runs == [("mc", 2)]
    after = read_rows(earlier / "runs.csv")
    assert after[:4] == before  # the very rows, wall times included: not run again
    assert len(after) == 6 and [row["seed"] for row in after[4:]] == [2, 2]
    assert "| mc | 3/3 |" in (earlier / "summary.md").read_text()
    assert json.loads((earlier / "settings.json").read_text())["seeds"] == [0, 1, 2]

    summary = snapshot(earlier)["summary.md"]
    assert compare(earlier, *SERIAL, "--seeds", "2", "--resume") == 0  # fewer seeds: the third is kept too
    assert counted_runs == [("mc", 2)] and read_rows(earlier / "runs.csv") == after
    assert (earlier / "summary.md").read_bytes() == summary


def test_resume_drops_a_partial_run_and_redoes_it(earlier, counted_runs, capsys):
    before = read_rows(earlier / "runs.csv")
    lines = (earlier / "runs.csv").read_text().splitlines(keepends=True)
    (earlier / "runs.csv").write_text("".join(lines[:-1]))  # seed 1 lost its final checkpoint
    assert compare(earlier, *SERIAL, "--seeds", "2", "--resume") == 0
    assert counted_runs == [("mc", 1)]
    assert "dropping the rows of the unfinished runs mc seed 1" in capsys.readouterr().err
    after = read_rows(earlier / "runs.csv")
    assert after[:2] == before[:2] and len(after) == 4
    redone = [{k: v for k, v in row.items() if k != "wall_time_s"} for row in after[2:]]
    assert redone == [{k: v for k, v in row.items() if k != "wall_time_s"} for row in before[2:]]  # same seed


def test_resume_into_an_empty_or_missing_folder_just_runs(tmp_path, counted_runs):
    (tmp_path / "empty").mkdir()
    for name in ("empty", "missing"):
        assert compare(tmp_path / name, *SERIAL, "--seeds", "1", "--resume") == 0
        assert len(read_rows(tmp_path / name / "runs.csv")) == 2
    assert counted_runs == [("mc", 0), ("mc", 0)]


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (["--timesteps", "400"], "timesteps 200, now 400"),
        (["--eval-every", "50"], "eval_every 100, now 50"),
        (["--eval-episodes", "3"], "eval_episodes 2, now 3"),
        (["--env-kwargs", '{"max_episode_steps": 50}'], 'env_kwargs {}, now {"max_episode_steps": 50}'),
        (["--config", "gamma.yaml"], "gamma 0.999, now 0.9"),
        (["--config", "mc.yaml"], "config mc.n_envs 16, now 4"),
    ],
)
def test_resume_refuses_other_settings(earlier, counted_runs, change, message):
    (earlier.parent / "gamma.yaml").write_text("gamma: 0.9\n")
    (earlier.parent / "mc.yaml").write_text("mc:\n  n_envs: 4\n")
    change = [str(earlier.parent / arg) if arg.endswith(".yaml") else arg for arg in change]
    before = snapshot(earlier)
    with pytest.raises(CliError, match=rf"--resume: .*runs.csv was made with other settings \({message}\)"):
        compare(earlier, *SERIAL, "--seeds", "2", *change, "--resume")
    assert snapshot(earlier) == before and counted_runs == []


@pytest.mark.parametrize(
    ("name", "content", "message"),
    [
        ("runs.csv", "algo,seed\nmc,0\n", r"runs.csv cannot be read as the runs of a comparison: its header"),
        ("runs.csv", None, r"runs.csv cannot be read as the runs of a comparison: line 3 has a cell"),
        ("settings.json", "{not json", r"settings.json cannot be read: it is not a JSON file"),
        ("settings.json", '{"format": 1}', r"settings.json cannot be read: its 'env_id' is missing"),
        ("settings.json", "", r"runs.csv has no settings.json beside it"),
    ],
)
def test_resume_refuses_files_it_cannot_read(earlier, counted_runs, name, content, message):
    if content is None:  # a number spoilt in the second row
        content = (earlier / name).read_text().replace(",208,", ",many,", 1)
    if name == "settings.json" and not content:
        (earlier / name).unlink()
    else:
        (earlier / name).write_text(content)
    before = snapshot(earlier)
    with pytest.raises(CliError, match=message):
        compare(earlier, *SERIAL, "--seeds", "2", "--resume")
    assert snapshot(earlier) == before and counted_runs == []


# ---------------------------------------------------------------------------------- whole files or none
def test_a_csv_writer_failing_half_way_leaves_the_earlier_runs_csv(earlier, monkeypatch):
    before = snapshot(earlier)
    real = csv.writer

    class FailingWriter:
        def __init__(self, file):
            self.writer, self.rows = real(file), 0

        def writerow(self, row):
            self.rows += 1
            if self.rows > 2:  # the header and one row are on their way to the disk
                raise OSError(28, "No space left on device")
            return self.writer.writerow(row)

    monkeypatch.setattr(csv, "writer", FailingWriter)
    with pytest.raises(OSError, match="No space left"):
        compare(earlier, *SERIAL, "--seeds", "1", "--overwrite")
    assert snapshot(earlier) == before and temporary_files(earlier) == []


def test_a_savefig_failing_half_way_leaves_the_earlier_curves(earlier, monkeypatch):
    before = snapshot(earlier)

    def failing_savefig(self, path, *args, **kwargs):
        Path(path).write_bytes(PNG_SIGNATURE + b"half a picture")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", failing_savefig)
    with pytest.raises(OSError, match="No space left"):
        compare(earlier, *SERIAL, "--seeds", "1", "--overwrite")
    after = snapshot(earlier)
    assert after["curves.png"] == before["curves.png"] and after["summary.md"] == before["summary.md"]
    assert len(read_rows(earlier / "runs.csv")) == 2  # the new run's rows, whole
    assert temporary_files(earlier) == []


def test_an_interrupted_overwrite_replaces_nothing_before_a_run_finished(earlier, monkeypatch, capsys):
    before = snapshot(earlier)

    def interrupted(specs, on_result, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(backends, "run_all", interrupted)
    with pytest.raises(KeyboardInterrupt):
        compare(earlier, *SERIAL, "--seeds", "3", "--overwrite")
    assert snapshot(earlier) == before
    assert "is left as it was" in capsys.readouterr().err


@pytest.mark.parametrize("mode", ["--overwrite", "--resume"])
def test_an_interrupted_rerun_keeps_the_runs_that_finished(earlier, monkeypatch, mode):
    before = read_rows(earlier / "runs.csv")
    real = backends.run_all

    def interrupted_after_one(specs, on_result, **kwargs):
        real(specs[:1], on_result, **kwargs)
        raise KeyboardInterrupt

    monkeypatch.setattr(backends, "run_all", interrupted_after_one)
    with pytest.raises(KeyboardInterrupt):
        compare(earlier, *SERIAL, "--seeds", "4", mode)
    rows = read_rows(earlier / "runs.csv")
    summary = (earlier / "summary.md").read_text()
    if mode == "--overwrite":
        assert [row["seed"] for row in rows] == [0, 0]  # seed 1's rows are gone: replaced
        assert "**Interrupted**: 1 of 4 runs had finished" in summary
    else:
        assert rows[:4] == before and [row["seed"] for row in rows[4:]] == [2, 2]
        assert "**Interrupted**: 3 of 4 runs had finished" in summary
    assert (earlier / "curves.png").read_bytes()[:8] == PNG_SIGNATURE and temporary_files(earlier) == []


# ------------------------------------------------------------------------------------------------ Ctrl-C
def live_processes() -> Iterator[tuple[int, list[str], bytes]]:
    """(pid, the fields of /proc/pid/stat after the command's name, the command line) of each live process."""
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
            command = Path(f"/proc/{entry}/cmdline").read_bytes()
        except OSError:
            continue
        fields = stat.rsplit(")", 1)[1].split()
        if fields[0] != "Z":  # not a zombie
            yield int(entry), fields, command


def session_processes(session: int) -> list[int]:
    """The live (not zombie) processes of a session, from /proc."""
    return [pid for pid, fields, _ in live_processes() if int(fields[3]) == session]


def commands(session: int) -> list[str]:
    """The command lines of a session's live processes."""
    return [command.decode(errors="replace") for _, fields, command in live_processes() if int(fields[3]) == session]


def data_rows(path: Path) -> int:
    try:
        return max(0, len(path.read_text().splitlines()) - 1)
    except OSError:
        return 0


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads the processes from /proc")
@pytest.mark.parametrize("target", ["process group", "parent only"])
def test_ctrl_c_with_two_workers_exits_at_once_and_leaves_no_process(tmp_path, target):
    """A terminal sends SIGINT to the whole process group; `kill -INT` to the parent only."""
    out = tmp_path / "out"
    command = [sys.executable, "-m", "sb3_mc", "compare", *LONG, "--eval-episodes", "2", "--workers", "2"]
    process = subprocess.Popen(
        [*command, "--out", str(out), "--no-progress"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        start_new_session=True,  # its own session: every process it starts is found by the session id
    )
    try:
        deadline = time.monotonic() + 120
        while data_rows(out / "runs.csv") == 0 and process.poll() is None and time.monotonic() < deadline:
            time.sleep(0.1)
        finished = data_rows(out / "runs.csv")
        assert finished > 0 and process.poll() is None, process.stderr.read().decode() if process.poll() else ""
        assert len(session_processes(process.pid)) >= 3  # the parent and its two workers
        began = time.monotonic()
        if target == "process group":
            os.killpg(process.pid, signal.SIGINT)
        else:
            os.kill(process.pid, signal.SIGINT)
        try:
            code = process.wait(timeout=EXIT_WITHIN_S)
        except subprocess.TimeoutExpired:
            pytest.fail(f"still running {EXIT_WITHIN_S} s after SIGINT")
        took = time.monotonic() - began
        # the fork server and the resource tracker end when the processes that hold their pipes have: give them,
        # and the kernel tearing down what was killed, a few seconds
        left = time.monotonic() + 5.0
        while session_processes(process.pid) and time.monotonic() < left:
            time.sleep(0.05)
        assert code == 130, process.stderr.read().decode()
        assert session_processes(process.pid) == [], f"left running after {took:.1f} s: {commands(process.pid)}"
        assert data_rows(out / "runs.csv") >= finished
        assert "**Interrupted**" in (out / "summary.md").read_text()
        assert temporary_files(out) == []
    finally:
        if session_processes(process.pid):
            os.killpg(process.pid, signal.SIGKILL)
        process.wait()
        process.stdout.close()
        process.stderr.close()
