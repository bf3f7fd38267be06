"""Bad input on the command line, as a fuzz table: every row is one line on stderr and exit code 2, nothing else.

Each row runs `train`, `show`, `evaluate` or `compare` with bad arguments (wrong types, out-of-range numbers,
missing files, files that are not models, folders where files belong, unknown ids, non-tabular envs, bad JSON
and YAML, conflicting options, unwritable paths) and must give exit code 2, exactly one line on stderr (the
command's `sb3-mc <command>: error: ...`), nothing on stdout (no work started), no traceback, and leave the
workspace as it was (no file created, half-written or changed). The rows run in-process, a few worker
processes at once (a small runner calls `sb3_mc.cli.main(argv)` and catches SystemExit); some also run as real
`python -m sb3_mc` commands.
"""

from __future__ import annotations

import json
import os
import shlex
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
from cli_helpers import FOREIGN_ENV, one_error_line, run_cli
from doc_shell import run_command

from sb3_mc.cli import main

WORKERS = 3
TIMEOUT = 240
ROOT = os.geteuid() == 0
# A folder nobody may write in: a read-only folder of our own, or /sys for root (root ignores the mode bits).
READ_ONLY = "/sys" if ROOT else "read_only"
GRID = "train --env GridWorld4x3-v0 --timesteps 300 --no-progress"
LAKE = "train --env FrozenLake-v1 --timesteps 300 --no-progress"
CMP = "compare --env GridWorld4x3-v0 --timesteps 200 --seeds 1 --algos mc --eval-episodes 2 --workers 1 --no-progress"

# (command line, a part of the error line)
ROWS: list[tuple[str, str]] = [
    (
        "train --env MountainCarContinuous-v0 --algo mc-prediction --policy random --timesteps 300 --no-progress",
        "cannot train on MountainCarContinuous-v0: ",
    ),
    # ---------------------------------------------------------------------------------------------- train: numbers
    (f"{GRID} --timesteps 0", "argument --timesteps: must be a positive integer"),
    (f"{GRID} --timesteps -5", "argument --timesteps: must be a positive integer"),
    (f"{GRID} --timesteps abc", "argument --timesteps: must be a positive integer"),
    (f"{GRID} --timesteps 1.5", "argument --timesteps: must be a positive integer"),
    (f"{GRID} --n-envs 0", "argument --n-envs: must be a positive integer"),
    (f"{GRID} --n-envs many", "argument --n-envs: must be a positive integer"),
    (f"{GRID} --n-envs 400000000", "400,000,000"),
    (f"{LAKE} --n-envs 400000000", "allowed: at most 100,000"),
    ("train --env Taxi-v4 --timesteps 300 --no-progress --n-envs 99000", "Taxi-v4 envs would need about"),
    (f"{GRID} --seed -1", "argument --seed: must be an integer from 0 to 4294967295 (seeds are non-negative)"),
    (f"{GRID} --seed abc", "argument --seed: must be an integer from 0"),
    (f"{GRID} --seed 1.5", "argument --seed: must be an integer from 0"),
    (f"{GRID} --seed 4294967296", "argument --seed: must be an integer from 0"),
    (f"{GRID} --gamma 2", "gamma must be"),
    (f"{GRID} --gamma 0", "gamma must be"),
    (f"{GRID} --gamma nan", "gamma must be"),
    (f"{GRID} --gamma abc", "argument --gamma: must be a number, got 'abc'"),
    (f"{GRID} --alpha 0", "alpha must be"),
    (f"{GRID} --alpha 1.5", "alpha must be"),
    (f"{GRID} --epsilon 1.5", "epsilon must be"),
    (f"{GRID} --epsilon -0.1", "epsilon must be"),
    (f"{GRID} --recency -1", "recency must be"),
    (f"{GRID} --recency 21", "recency must be"),
    (f"{GRID} --recency x", "argument --recency: must be an integer, got 'x'"),
    (f"{GRID} --log-interval 0", "argument --log-interval: must be a positive integer"),
    (f"{GRID} --verbose 9", "verbose must be"),
    (f"{GRID} --algo sarsa", "argument --algo: invalid choice: 'sarsa'"),
    # ------------------------------------------------------------------------------------ train: conflicting options
    (f"{GRID} --alpha 0.1 --recency 2", "--alpha (a constant step size) and --recency"),
    (f"{GRID} --algo mc-prediction --epsilon 0.1", "--epsilon is for --algo mc"),
    (f"{GRID} --policy random", "--policy is for --algo mc-prediction"),
    (f"{GRID} --algo mc-off-policy --start-rule racing", "--start-rule is for --algo mc (exploring starts of control)"),
    (f"{GRID} --start-rule racing --no-exploring-starts", "start_rule='racing' chooses where exploring starts start"),
    (f"{GRID} --start-rule adaptive", "argument --start-rule: invalid choice: 'adaptive'"),
    (f"{GRID} --algo mc-prediction --no-cut-loops", "--no-cut-loops is for --algo mc (the greedy loops of control)"),
    # ---------------------------------------------------------------------------------- train: the evaluated policy
    (
        f"{GRID} --algo mc-prediction --policy missing.zip",
        "not 'optimal', 'random' or a saved model file (no file missing.zip)",
    ),
    (
        f"{GRID} --algo mc-prediction --policy Optimal",
        "not 'optimal', 'random' or a saved model file (no file Optimal nor Optimal.zip)",
    ),
    (f"{GRID} --algo mc-prediction --policy ppo.zip", "ppo.zip is not a saved sb3-mc model"),
    (f"{GRID} --algo mc-prediction --policy folder", "folder is a folder, not a saved model"),
    (f"{GRID} --algo mc-prediction --policy prediction.zip", "a MonteCarloControl model is needed"),
    (f"{LAKE} --algo mc-prediction --policy model.zip", "--policy model.zip: the policy array must hold one action"),
    # -------------------------------------------------------------------------------------------- train: env ids
    ("train --env CartPole-v1 --timesteps 300", "unsupported observation space"),
    ("train --env NoSuchEnv-v0", "unknown env id 'NoSuchEnv-v0'"),
    ("train --env Taxi-v3", "unknown env id 'Taxi-v3'"),
    ("train --env ''", "unknown env id ''"),
    ("train --env no_such_module:Foo-v0", "cannot import its module 'no_such_module'"),
    (f"{GRID} --gym-packages no_such_module", "cannot import gym package 'no_such_module'"),
    (f"{GRID} --gym-packages broken_package", "cannot import gym package 'broken_package'"),
    # ------------------------------------------------------------------------------------------ train: env kwargs
    (f"{GRID} --env-kwargs '{{not json'", "--env-kwargs must be a JSON object"),
    (f"{GRID} --env-kwargs '[1, 2]'", "--env-kwargs must be a JSON object"),
    (
        f"""{LAKE} --env-kwargs '{{"map_name": "nope"}}'""",
        """cannot make FrozenLake-v1 with --env-kwargs {"map_name": """,
    ),
    (f"""{LAKE} --env-kwargs '{{"nope": 1}}'""", "unexpected keyword argument 'nope'"),
    ("""train --env GridWorld-v0 --env-kwargs '{"rows": 0}'""", "rows must be a positive integer"),
    (f"""{GRID} --env-kwargs '{{"render_mode": "human"}}'""", "render_mode must be"),
    # --------------------------------------------------------------------------------------- train: output paths
    (f"{GRID} --save /proc/sb3-mc/model", "--save /proc/sb3-mc/model: cannot write in /proc"),
    (f"{GRID} --save notes.txt/model", "notes.txt is a file, not a folder"),
    (f"{GRID} --save folder", "folder is a folder, where a file is to be written"),
    (f"{GRID} --save {READ_ONLY}/model", f"cannot write in {READ_ONLY}"),
    (f"{GRID} --save ''", "--save needs a path"),
    (f"{GRID} --save {'m' * 300}", "File name too long"),
    (f"{GRID} --save dangling/model", "dangling is a broken symbolic link"),
    (f"{GRID} --log-dir notes.txt", "--log-dir notes.txt: it is a file, where a folder is needed"),
    (f"{GRID} --log-dir /proc/sb3-mc-log", "cannot write in /proc"),
    (f"{GRID} --log-dir logs", "logs/progress.csv is a folder, where a file is to be written"),
    (f"{GRID} --log-dir {READ_ONLY}/logs", f"cannot write in {READ_ONLY}"),
    (f"{GRID} --tensorboard notes.txt", "--tensorboard notes.txt: it is a file"),
    (f"{GRID} --tensorboard notes.txt/tb", "notes.txt is a file, not a folder"),
    (f"{GRID} --save saved --log-dir notes.txt", "--log-dir notes.txt: it is a file"),
    (f"{GRID} --save both.zip --log-dir both.zip", "--save both.zip is where --log-dir writes"),
    (f"{GRID} --save new_logs/progress.csv --log-dir new_logs", "is where --log-dir writes"),
    (f"{GRID} --save saved --log-dir new_logs --tensorboard new_tb --gamma 2", "gamma must be"),
    (f"""{LAKE} --save saved --log-dir new_logs --env-kwargs '{{"map_name": "nope"}}'""", "cannot make FrozenLake-v1"),
    # ---------------------------------------------------------------------------------------------- train: usage
    ("train", "the following arguments are required: --env"),
    ("train --env", "argument --env: expected one argument"),
    (f"{GRID} --bogus", "unrecognized arguments: --bogus"),
    ("", "a command is needed: train, show, evaluate or compare"),
    ("frobnicate", "invalid choice: 'frobnicate'"),
    # ----------------------------------------------------------------------------------------------------- show
    ("show missing.zip", "no such file: missing.zip"),
    ("show missing", "no such file: missing (nor missing.zip)"),
    ("show --gym-packages envs runs/mc_4x3", "required: path (if it was given after --gym-packages, which takes every"),
    ("show folder", "folder is a folder, not a saved model"),
    ("show notes.txt", "notes.txt is not a saved sb3-mc model"),
    ("show notzip.zip", "notzip.zip is not a saved sb3-mc model"),
    ("show empty.zip", "empty.zip is not a saved sb3-mc model"),
    ("show garbage.zip", "garbage.zip is not a saved sb3-mc model (torch cannot read the tensors saved in it"),
    ("show ppo.zip", "ppo.zip is not a saved sb3-mc model"),
    ("show model.zip --png folder", "--png folder: folder is a folder, where a file is to be written"),
    ("show model.zip --png notes.txt/x.png", "notes.txt is a file, not a folder"),
    ("show model.zip --png /proc/sb3-mc.png", "cannot write in /proc"),
    (f"show model.zip --png {READ_ONLY}/x.png", f"cannot write in {READ_ONLY}"),
    ("show", "the following arguments are required: path"),
    ("show model.zip --gym-packages no_such_module", "cannot import gym package 'no_such_module'"),
    # ------------------------------------------------------------------------------------------------- evaluate
    ("evaluate garbage.zip", "torch cannot read the tensors saved in it"),
    ("evaluate model.zip --seed -1", "argument --seed: must be an integer from 0 to 4294967295"),
    ("evaluate model.zip --seed abc", "argument --seed: must be an integer from 0"),
    ("evaluate model.zip --seed 1.5", "argument --seed: must be an integer from 0"),
    ("evaluate model.zip --episodes 0", "argument --episodes: must be a positive integer"),
    ("evaluate model.zip --episodes -3", "argument --episodes: must be a positive integer"),
    ("evaluate folder", "folder is a folder, not a saved model"),
    ("evaluate prediction.zip", "evaluated a callable policy that was not saved"),
    ("evaluate empty.zip", "empty.zip is not a saved sb3-mc model"),
    ("evaluate missing.zip --episodes 5", "no such file: missing.zip"),
    # -------------------------------------------------------------------------------------------------- compare
    (f"{CMP} --out notes.txt", "--out notes.txt: it is a file, where a folder is needed"),
    (f"{CMP} --out notes.txt/sub", "notes.txt is a file, not a folder"),
    (f"{CMP} --out /proc/sb3-mc-out", "cannot write in /proc"),
    (f"{CMP} --out {READ_ONLY}/out", f"cannot write in {READ_ONLY}"),
    (f"{CMP} --out compared", "compared/runs.csv is a folder, where a file is to be written"),
    (f"{CMP} --out ''", "--out needs a path"),
    (f"{CMP} --out c1 --workers 0", "argument --workers: must be a positive integer"),
    (f"{CMP} --out c2 --workers abc", "argument --workers: must be a positive integer"),
    (f"{CMP} --out c3 --seeds 0", "argument --seeds: must be a positive integer"),
    (f"{CMP} --out c4 --seeds 1000000", "1,000,000 runs (algorithms x --seeds) are too many; allowed: at most 10,000"),
    (f"{CMP} --out c5 --eval-every 0", "argument --eval-every: must be a positive integer"),
    (f"{CMP} --out c6 --eval-every 500", "--eval-every 500 is more than --timesteps 200"),
    (f"{CMP} --out c7 --timesteps 100000000 --eval-every 1", "checkpoints per run"),
    (f"{CMP} --out c8 --eval-episodes 0", "argument --eval-episodes: must be a positive integer"),
    (f"{CMP} --out c9 --eval-episodes x", "argument --eval-episodes: must be a positive integer"),
    (f"{CMP} --out c10 --algos sarsa", "unknown algorithm 'sarsa'"),
    (f"{CMP} --out c11 --algos", "argument --algos: expected at least one argument"),
    (f"{CMP} --out c12 --timesteps 0", "argument --timesteps: must be a positive integer"),
    (f"{CMP} --out c13 --backend nope", "argument --backend: invalid choice"),
    (f"{CMP} --out c14 --ray-address 127.0.0.1:1", "--ray-address needs --backend ray"),
    (f"{CMP} --out c15 --env CartPole-v1", "cannot compare on CartPole-v1"),
    (f"{CMP} --out c16 --env NoSuchEnv-v0", "unknown env id 'NoSuchEnv-v0'"),
    (f"""{CMP} --out c17 --env FrozenLake-v1 --env-kwargs '{{"map_name": "nope"}}'""", "cannot make FrozenLake-v1"),
    (f"{CMP} --out c18 --env-kwargs '[1]'", "--env-kwargs must be a JSON object"),
    ("compare --env GridWorld4x3-v0 --timesteps 200", "the following arguments are required: --out"),
    (f"{CMP} --out c19 --config missing.yaml", "--config: no such file: missing.yaml"),
    (f"{CMP} --out c20 --config folder", "--config folder is a folder"),
    (f"{CMP} --out c21 --config invalid.yaml", "is not valid YAML"),
    (f"{CMP} --out c22 --config list.yaml", "must be a mapping (gamma, mc, ppo, dqn), got list"),
    (f"{CMP} --out c23 --config unknown.yaml", "unknown keys ['sarsa']"),
    (f"{CMP} --out c24 --config gamma.yaml", "config gamma must be in (0, 1]"),
    (f"{CMP} --out c25 --config section.yaml --algos ppo", "section 'ppo' must be a mapping of settings"),
    (f"{CMP} --out c26 --config no_such_argument.yaml --algos ppo", "config ppo: its settings are refused"),
    (f"{CMP} --out c27 --config binary.yaml", "cannot be read as a UTF-8 text file"),
    (f"{CMP} --out c28 --config seed.yaml --algos ppo", "config ppo.seed is not allowed: seeds come from --seeds"),
    (f"{CMP} --out c29 --config no_envs.yaml --algos dqn", "config dqn.n_envs must be a positive integer"),
    (f"{CMP} --out c30 --config many_envs.yaml --algos ppo", "config ppo.n_envs 1,000,000"),
    (f"{CMP} --out c31 --config schedule.yaml --algos dqn", "config dqn: its settings are refused"),
    (f"{CMP} --out c32 --config number_keys.yaml --algos ppo", "the keys of section 'ppo' must be names"),
    (f"{CMP} --out c33 --config gamma_text.yaml", "config gamma must be a number in (0, 1], got '0.9'"),
    (f"{CMP} --out c34 --config gamma_bool.yaml", "config gamma must be a number in (0, 1], got True"),
]

# Rows that also run as `python -m sb3_mc` commands (started as a fresh process would, stderr as a user sees it).
REAL = [
    f"{GRID} --save /proc/sb3-mc/model",
    f"""{LAKE} --env-kwargs '{{"map_name": "nope"}}'""",
    "show garbage.zip",
    "evaluate model.zip --seed -1",
    f"{GRID} --timesteps 0",
    f"{CMP} --out notes.txt",
    "",
]

CONFIGS = {
    "invalid.yaml": "ppo: [\n",
    "list.yaml": "- 1\n",
    "unknown.yaml": "sarsa: {}\n",
    "gamma.yaml": "gamma: 2\n",
    "section.yaml": "ppo: [1, 2]\n",
    "no_such_argument.yaml": "ppo:\n  no_such_argument: 1\n",
    "seed.yaml": "ppo:\n  seed: 1\n",
    "no_envs.yaml": "dqn:\n  n_envs: 0\n",
    "many_envs.yaml": "ppo:\n  n_envs: 1000000\n",
    "schedule.yaml": "dqn:\n  learning_rate: lin_abc\n",
    "number_keys.yaml": "ppo:\n  1: 2\n",
    "gamma_text.yaml": 'gamma: "0.9"\n',
    "gamma_bool.yaml": "gamma: true\n",
}

RUNNER = r"""
import contextlib, io, json, sys, traceback, warnings
from sb3_mc.cli import main

for argv in json.loads(sys.argv[1]):
    out, err = io.StringIO(), io.StringIO()
    with warnings.catch_warnings():
        warnings.simplefilter("default", append=True)  # a new filter: each warning shows again, as in a new process
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = main(argv)
            except SystemExit as stop:
                code = stop.code
            except BaseException:
                traceback.print_exc()
                code = None
    print(json.dumps({"argv": argv, "code": code, "stdout": out.getvalue(), "stderr": err.getvalue()}), flush=True)
"""


def make_workspace(ws: Path) -> None:
    """Models good and bad, files and folders in the way, configs, and a gym package that fails to import."""
    assert (
        main(["train", "--env", "GridWorld4x3-v0", "--timesteps", "500", "--no-progress", "--save", str(ws / "model")])
        == 0
    )
    # A prediction model as earlier versions of `sb3-mc train --policy random` saved it: its policy a callable,
    # which cannot be saved with it.
    from sb3_mc import MonteCarloPrediction

    prediction = MonteCarloPrediction(lambda _obs: 0, "GridWorld4x3-v0", seed=0).learn(500)
    prediction.env_id, prediction.env_kwargs, prediction.gym_packages = "GridWorld4x3-v0", {}, []
    prediction.save(ws / "prediction")
    with zipfile.ZipFile(ws / "model.zip") as source, zipfile.ZipFile(ws / "garbage.zip", "w") as target:
        for item in source.infolist():
            target.writestr(item, b"garbage " * 64 if item.filename == "policy.pth" else source.read(item.filename))
    from stable_baselines3 import PPO

    PPO("MlpPolicy", "CartPole-v1", n_steps=64, device="cpu").save(ws / "ppo.zip")
    (ws / "notzip.zip").write_bytes(b"not a zip file")
    zipfile.ZipFile(ws / "empty.zip", "w").close()
    (ws / "notes.txt").write_text("a file, not a folder\n")
    (ws / "folder").mkdir()
    (ws / "logs" / "progress.csv").mkdir(parents=True)
    (ws / "compared" / "runs.csv").mkdir(parents=True)
    (ws / "broken_package.py").write_text("raise RuntimeError('this gym package is broken')\n")
    (ws / "binary.yaml").write_bytes(b"\xff\xfe\x00garbage\x81")
    (ws / "dangling").symlink_to(ws / "nowhere")
    for name, text in CONFIGS.items():
        (ws / name).write_text(text)
    if not ROOT:
        (ws / READ_ONLY).mkdir()
        (ws / READ_ONLY).chmod(0o555)


def snapshot(ws: Path) -> dict[str, tuple[bool, int, int]]:
    """Every path under `ws` with (is a folder, size, modification time)."""
    found = {}
    for path in sorted(ws.rglob("*")):
        info = path.lstat()
        found[str(path.relative_to(ws))] = (path.is_dir(), info.st_size, info.st_mtime_ns)
    return found


def worker_env() -> dict[str, str]:
    return {**os.environ, "PYTHONDONTWRITEBYTECODE": "1"}  # importing broken_package writes no __pycache__


def run_rows(ws: Path, rows: list[list[str]]) -> dict[str, dict]:
    """Run the rows in WORKERS in-process runners and, meanwhile, the REAL rows as `python -m sb3_mc` commands."""
    chunks = [rows[i::WORKERS] for i in range(WORKERS)]
    runners = [
        subprocess.Popen(
            [sys.executable, "-c", RUNNER, json.dumps(chunk)],
            cwd=ws,
            env=worker_env(),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for chunk in chunks
    ]
    results: dict[str, dict] = {}
    for line in REAL:  # while the runners run: each as a fresh `python -m sb3_mc` would (doc_shell.run_command)
        code, out, err = run_command(["python", "-m", "sb3_mc", *shlex.split(line)], env=worker_env(), folder=str(ws))
        results[f"real: {line}"] = {"code": code, "stdout": out, "stderr": err}
    for runner in runners:
        out, err = runner.communicate(timeout=TIMEOUT)
        assert runner.returncode == 0, err
        for line in out.splitlines():
            result = json.loads(line)
            results[shlex.join(result["argv"])] = result
    return results


@pytest.fixture(scope="module")
def outcome(tmp_path_factory):
    ws = tmp_path_factory.mktemp("bad_input")
    make_workspace(ws)
    before = snapshot(ws)
    results = run_rows(ws, [shlex.split(line) for line, _ in ROWS])
    after = snapshot(ws)
    if not ROOT:
        (ws / READ_ONLY).chmod(0o755)
    return results, before, after


def row_id(line: str) -> str:
    return line.replace(GRID, "GRID").replace(LAKE, "LAKE").replace(CMP, "CMP") or "(no command)"


def assert_one_error_line(result: dict, expected: str = "") -> None:
    stderr = result["stderr"]
    assert "Traceback" not in stderr and "Traceback" not in result["stdout"], stderr
    assert result["code"] == 2, stderr
    lines = stderr.splitlines()
    assert len(lines) == 1, stderr
    assert lines[0].startswith("sb3-mc") and ": error: " in lines[0], lines[0]
    assert expected in lines[0], lines[0]
    assert result["stdout"] == "", result["stdout"]


@pytest.mark.parametrize(("line", "expected"), ROWS, ids=[row_id(line) for line, _ in ROWS])
def test_bad_input_is_one_line_and_exit_code_2(outcome, line, expected):
    results, _, _ = outcome
    assert_one_error_line(results[shlex.join(shlex.split(line))], expected)


@pytest.mark.parametrize("line", REAL, ids=[row_id(line) for line in REAL])
def test_in_a_real_process_too(outcome, line):
    results, _, _ = outcome
    expected = dict(ROWS)[line]
    result = results[f"real: {line}"]
    assert_one_error_line(result, expected)
    command = shlex.split(line)[0] if line else ""
    assert result["stderr"].startswith(f"sb3-mc {command}: error: " if command else "sb3-mc: error: ")


def test_nothing_is_written_or_changed(outcome):
    _, before, after = outcome
    assert after == before, {key: after.get(key) for key in set(before) ^ set(after)}
    assert not Path("/proc/sb3-mc").exists() and not Path("/sys/model").exists()


def test_the_table_is_large_and_covers_every_command():
    commands = [shlex.split(line)[0] if line else "" for line, _ in ROWS]
    assert len(ROWS) >= 60 and {"train", "show", "evaluate", "compare"} <= set(commands)
    assert len(set(line for line, _ in ROWS)) == len(ROWS)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["train", "--env", "CartPole-v1", "--timesteps", "10"], "unsupported observation space"),
        (["train", "--env", "NoSuchEnv-v0"], "unknown env id"),
        (["train", "--env", "GridWorld4x3-v0", "--env-kwargs", "{not json"], "JSON"),
        (["train", "--env", "GridWorld-v0", "--env-kwargs", '{"rows": 0}'], "rows must be a positive integer"),
        (["train", "--env", "GridWorld4x3-v0", "--gamma", "2"], "gamma must be a number in"),
        (["show", "/no/such/model.zip"], "no such file"),
        (["evaluate", "/no/such/model"], "no such file"),
        (["train", "--env", "19Walk-v0"], "pass --gym-packages MODULE, or give the id as MODULE:19Walk-v0"),
        (["train", "--env", "no_such_module:Walk-v0"], "env id 'no_such_module:Walk-v0': cannot import its module"),
        (["train", "--env", "foreign_env_package:NoWalk-v0"], "importing 'foreign_env_package' does not register"),
        (["train", "--env", "19Walk-v0", "--gym-packages", "no_such_module"], "cannot import gym package"),
    ],
)
def test_bad_input_gives_one_line_and_exit_code_2(args, message):
    result = run_cli(*args, env=FOREIGN_ENV)  # foreign_env_package can be imported, but nothing imports it here
    assert message in one_error_line(result)


def test_an_unwritable_save_is_refused_before_training():
    """A billion steps would take hours: the --save that cannot be written stops the command before the first."""
    args = ["--timesteps", "1000000000", "--no-progress", "--save", "/proc/sb3-mc/model"]
    result = run_cli("train", "--env", "GridWorld4x3-v0", *args)
    assert "--save /proc/sb3-mc/model: cannot write in /proc" in one_error_line(result) and result.stdout == ""


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write in read-only folders and files")
def test_a_read_only_folder_or_file_is_refused(tmp_path):
    folder = tmp_path / "read_only"
    folder.mkdir()
    folder.chmod(0o555)
    model = tmp_path / "model.zip"
    model.write_text("kept as it is")
    model.chmod(0o444)
    try:
        train = ["train", "--env", "GridWorld4x3-v0", "--timesteps", "300", "--no-progress"]
        assert f"cannot write in {folder}" in one_error_line(run_cli(*train, "--save", str(folder / "model")))
        assert "is read-only" in one_error_line(run_cli(*train, "--save", str(model)))
        assert sorted(path.name for path in tmp_path.iterdir()) == ["model.zip", "read_only"]
        assert not any(folder.iterdir()) and model.read_text() == "kept as it is"
    finally:
        folder.chmod(0o755)


def test_a_file_that_is_not_a_model(tmp_path):
    bogus = tmp_path / "bogus.zip"
    bogus.write_bytes(b"not a zip at all")
    result = run_cli("show", str(bogus))
    assert result.returncode != 0 and "Traceback" not in result.stderr and "not a" in result.stderr
