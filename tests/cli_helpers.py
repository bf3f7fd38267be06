"""What the tests of the `sb3-mc` command line share: running it in a process and reading its one error line."""

import os
import subprocess
import sys
from pathlib import Path

from doc_shell import run_command

TESTS = Path(__file__).resolve().parent


# The tests folder on PYTHONPATH makes `foreign_env_package` (gym-classics2's envs) importable, not imported.
FOREIGN_ENV = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(TESTS), os.environ.get("PYTHONPATH")]))}


def run_cli(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    """`python -m sb3_mc ARGS` as a fresh process runs it (see `doc_shell.run_command`: a forked child of a process
    that has imported torch once, which saves about 2 s a command)."""
    code, out, err = run_command(["python", "-m", "sb3_mc", *args], env=env)
    return subprocess.CompletedProcess([sys.executable, "-m", "sb3_mc", *args], code, out, err)


def one_error_line(result: subprocess.CompletedProcess) -> str:
    """The only line on stderr of a failed command (no traceback), which exited with code 2."""
    assert result.returncode == 2 and "Traceback" not in result.stderr, result.stderr
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, result.stderr
    return lines[0]
