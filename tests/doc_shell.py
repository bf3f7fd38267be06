"""Runs the ```bash examples of the docs for tests/test_docs.py, cheaply: one forked process per block.

It also runs the command line for the tests of the `sb3-mc` command (`run_command`): one command in a forked
child that starts as a fresh `python -m ...` would, with the environment, PYTHONPATH and folder it is given.

Starting `sb3-mc` afresh costs about 2 s of CPU (torch and Stable-Baselines3 are imported each time), and the docs
hold some forty commands. So a block runs in a child of multiprocessing's fork server, which has imported them
once, and each of its lines runs there as the venv would run it. Not a child forked from the test process: once
torch has run an operation there, its thread pool makes a forked child hang in its first parallel operation.

- `sb3-mc ...` and `sb3-mc-zoo ...`: the venv's console-script entry point of that name, called with the words;
- `python -m MODULE ...` and `python SCRIPT ...`: the module or script run as `__main__` with that `sys.argv`;
- `export NAME=VALUE` (with `$NAME` expanded) and `cat > FILE <<'END'` ... `END` as in bash.

A command that fails stops the block (as `bash -e`); any other kind of line is refused, so a block the tests
cannot run is marked in the docs instead. The child's stdout and stderr (its subprocesses' included) are the
block's output. Lines may continue with a backslash; `#` starts a comment.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import re
import runpy
import shlex
import subprocess
import sys
import tempfile
import traceback
from collections.abc import Mapping
from importlib.metadata import entry_points
from pathlib import Path

HEREDOC = re.compile(r"^cat > (\S+) <<'(\w+)'$")
# What the fork server imports before it forks a block's child (none of it runs torch, so no threads are forked).
PRELOAD = [
    "doc_shell",
    "torch",
    "stable_baselines3",
    "sb3_mc.mc_control",
    "sb3_mc.cli.train",
    "sb3_mc.cli.compare.command",
]


def _fresh_sys_path() -> list[str]:
    """The sys.path of a fresh interpreter of this venv, without its first entry and without PYTHONPATH."""
    env = {name: value for name, value in os.environ.items() if name != "PYTHONPATH"}
    code = "import json, sys; print(json.dumps(sys.path[1:]))"
    found = subprocess.run([sys.executable, "-c", code], env=env, cwd="/", capture_output=True, text=True, check=True)
    return json.loads(found.stdout)


# Worked out once per process that imports this module (the test process, and the fork server: PRELOAD).
FRESH_SYS_PATH = _fresh_sys_path()


def commands_of(text: str) -> list[tuple]:
    """The block as ("run", words), ("export", name, value) and ("write", path, text) steps, in order."""
    lines = text.splitlines()
    steps: list[tuple] = []
    i = 0
    while i < len(lines):
        line = lines[i]
        i += 1
        while line.rstrip().endswith("\\") and i < len(lines):
            line = line.rstrip()[:-1] + " " + lines[i].strip()
            i += 1
        heredoc = HEREDOC.match(line.strip())
        if heredoc:
            end = lines.index(heredoc.group(2), i)
            steps.append(("write", heredoc.group(1), "\n".join(lines[i:end]) + "\n"))
            i = end + 1
            continue
        words = shlex.split(line, comments=True)
        if not words:
            continue
        if words[0] == "export" and len(words) == 2 and "=" in words[1]:
            steps.append(("export", *words[1].split("=", 1)))
        else:
            steps.append(("run", words))
    return steps


def _console_script(name: str):
    found = [ep for ep in entry_points(group="console_scripts") if ep.name == name]
    if not found:
        raise SystemExit(f"{name}: no such console script in this environment")
    return found[0].load()


def _run(words: list[str]) -> int:
    """Run one command line in this process; its exit code."""
    name, args = words[0], words[1:]
    try:
        if name in ("sb3-mc", "sb3-mc-zoo"):
            sys.argv = [name, *args]
            return int(_console_script(name)(args) or 0)
        if name == "python" and args[:1] == ["-m"]:
            sys.argv = [args[1], *args[2:]]
            runpy.run_module(args[1], run_name="__main__", alter_sys=True)
            return 0
        if name == "python" and args:
            sys.argv = list(args)
            runpy.run_path(args[0], run_name="__main__")
            return 0
    except SystemExit as stop:
        code = stop.code
        if code is None or isinstance(code, int):
            return int(code or 0)
        print(code, file=sys.stderr)
        return 1
    print(f"not a command the doc tests run: {shlex.join(words)} (mark the block as not run)", file=sys.stderr)
    return 127


def _child(steps: list[tuple], folder: str, output: str) -> None:
    fd = os.open(output, os.O_WRONLY | os.O_CREAT | os.O_TRUNC)
    os.dup2(fd, 1)
    os.dup2(fd, 2)
    sys.stdout = open(1, "w", buffering=1, closefd=False)
    sys.stderr = open(2, "w", buffering=1, closefd=False)
    code = 0
    try:
        os.chdir(folder)
        os.environ["PWD"] = folder
        os.environ["MPLBACKEND"] = "Agg"
        for step in steps:
            if step[0] == "write":
                Path(step[1]).write_text(step[2])
            elif step[0] == "export":
                value = os.path.expandvars(step[2])
                os.environ[step[1]] = value
                if step[1] == "PYTHONPATH":
                    sys.path[:0] = [p for p in value.split(os.pathsep) if p and p not in sys.path]
            else:
                code = _run(step[1])
                if code:
                    print(f"exit code {code}: {shlex.join(step[1])}", file=sys.stderr)
                    break
    except BaseException:
        traceback.print_exc()
        code = 1
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


def run_block(text: str, folder: Path, timeout: float = 600.0) -> tuple[int, str]:
    """Run a bash block's commands in a child forked from this process, in `folder`: (exit code, output)."""
    steps = commands_of(text)
    output = folder / ".block-output"
    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload(PRELOAD)  # heeded when this process starts its fork server
    child = context.Process(target=_child, args=(steps, str(folder), str(output)))
    child.start()
    child.join(timeout)
    if child.is_alive():
        child.kill()
        child.join()
        return -9, output.read_text() + f"\n(killed after {timeout} s)"
    return child.exitcode, output.read_text()


def _command_child(words: list[str], env: dict[str, str], folder: str, out: str, err: str) -> None:
    for fd, path in ((1, out), (2, err)):
        os.dup2(os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC), fd)
    sys.stdout = open(1, "w", buffering=1, closefd=False)
    sys.stderr = open(2, "w", buffering=1, closefd=False)
    sys.stdin = open(os.devnull)
    code = 1
    try:
        os.chdir(folder)
        os.environ.clear()
        os.environ.update(env)
        extra = [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]
        # as Python starts: the script's folder (`python SCRIPT`) or the current one (`python -m`), PYTHONPATH, the venv
        first = os.path.dirname(os.path.abspath(words[1])) if words[:1] == ["python"] and words[1] != "-m" else folder
        sys.path[:] = [first, *extra, *FRESH_SYS_PATH]
        code = _run(words)
    except BaseException:
        traceback.print_exc()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


def run_command(
    words: list[str], env: Mapping[str, str] | None = None, folder: str | None = None, timeout: float = 300.0
) -> tuple[int, str, str]:
    """Run one command line (`python -m MODULE ...`, `sb3-mc ...`) in a child of the fork server, as a fresh
    process started with `env` (default: this one's) in `folder` (default: the current one) would run it:
    (exit code, stdout, stderr)."""
    folder = folder or os.getcwd()
    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload(PRELOAD)  # heeded when this process starts its fork server
    with tempfile.TemporaryDirectory() as scratch:
        out, err = os.path.join(scratch, "stdout"), os.path.join(scratch, "stderr")
        child = context.Process(
            target=_command_child, args=(list(words), dict(os.environ if env is None else env), folder, out, err)
        )
        child.start()
        child.join(timeout)
        if child.is_alive():
            child.kill()
            child.join()
        with open(out) as stdout, open(err) as stderr:
            return child.exitcode, stdout.read(), stderr.read()
