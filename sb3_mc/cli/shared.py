"""What the commands of `sb3-mc` (train, show, evaluate, compare) and `sb3-mc-zoo` share: one-line errors,
argument types, output paths, env counts, env ids, `--env-kwargs` and `--gym-packages`.

It imports nothing of the commands, so that `compare` and the zoo use it without loading them. Everything
here checks input before any work starts and reports it as a `CliError`: one line on stderr and exit code 2
(`run_command`).
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import json
import os
import sys
import tempfile
import tracemalloc
import warnings
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, NoReturn

import gymnasium as gym

from envs import memory
from sb3_mc.common.env_ids import env_spec, import_gym_packages, split_id

__all__ = [
    "MAX_PYTHON_ENVS",
    "PLOTS_HINT",
    "RECORDED_KWARGS",
    "RECORDED_PACKAGES",
    "ArgumentParser",
    "CliError",
    "add_env_arguments",
    "add_gym_packages_argument",
    "check_env_id",
    "check_python_env_count",
    "error_text",
    "import_packages",
    "integer",
    "kwargs_text",
    "merge_packages",
    "need_package",
    "number",
    "output_dir",
    "output_file",
    "parse_env_kwargs",
    "positive_int",
    "run_command",
    "seed",
    "show_warnings_as_lines",
]

INSTALL_HINT = "install it, or put its folder on PYTHONPATH"
PLOTS_HINT = "pip install 'sb3-mc[plots]'"
RECORDED_PACKAGES = "; added to the ones `train` recorded on the model"
RECORDED_KWARGS = "the env kwargs recorded on the model"
MAX_SEED = 2**32 - 1  # what numpy's and SB3's global seeding take
MAX_PYTHON_ENVS = 100_000  # a DummyVecEnv steps its envs one by one in Python: more is no use, and slow to build
SAMPLE_ENVS = 8  # envs built to measure what one takes in memory


class CliError(Exception):
    """A problem with the command's input, reported as one line without a traceback."""


def _one_line(error: BaseException | str) -> str:
    text = " ".join(str(error).split())
    return text or type(error).__name__


def error_text(error: BaseException) -> str:
    """An exception as a short phrase: its first line, after its type unless it is a ValueError or TypeError."""
    lines = [line.strip() for line in str(error).splitlines() if line.strip()]
    text = lines[0] if lines else ""
    if isinstance(error, (ValueError, TypeError)) and not isinstance(error, UnicodeError) and text:
        return text
    return f"{type(error).__name__}: {text}" if text else type(error).__name__


def kwargs_text(kwargs: dict[str, Any]) -> str:
    """Env kwargs as they would be typed on the command line (JSON), or as Python for what JSON cannot say."""
    try:
        return json.dumps(kwargs)
    except (TypeError, ValueError):
        return repr(kwargs)


# --------------------------------------------------------------------------------------------- parser
class ArgumentParser(argparse.ArgumentParser):
    """argparse's parser, whose usage errors are one line on stderr (`prog: error: ...`) with exit code 2.

    Subcommand parsers are made of the same class, so they report the same way.
    """

    def error(self, message: str) -> NoReturn:
        hint = f" (see {self.prog} --help)" if message.startswith("unrecognized arguments") else ""
        if "arguments are required: path" in message and "--gym-packages" in self._option_string_actions:
            hint = " (if it was given after --gym-packages, which takes every word after it, put the path first)"
        self.exit(2, f"{self.prog}: error: {_one_line(message)}{hint}\n")


def _integer(text: str, allowed: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be {allowed}, got {text!r}") from None


def integer(text: str) -> int:
    """argparse type: an integer (its range is the algorithm's to check)."""
    return _integer(text, "an integer")


def number(text: str) -> float:
    """argparse type: a number (its range is the algorithm's to check)."""
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None


def positive_int(text: str) -> int:
    """argparse type: an integer >= 1."""
    allowed = "a positive integer (1, 2, 3, ...)"
    value = _integer(text, allowed)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be {allowed}, got {text!r}")
    return value


def seed(text: str) -> int:
    """argparse type: a seed, an integer from 0 to 2**32 - 1 (seeds are non-negative)."""
    allowed = f"an integer from 0 to {MAX_SEED} (seeds are non-negative)"
    value = _integer(text, allowed)
    if not 0 <= value <= MAX_SEED:
        raise argparse.ArgumentTypeError(f"must be {allowed}, got {text!r}")
    return value


# ------------------------------------------------------------------------------------------ arguments
def add_env_arguments(parser: argparse.ArgumentParser, env_help: str, packages_help: str = "") -> None:
    """`--env` (required; `Id` or `module:Id`) and `--gym-packages` on a command that makes envs from an id."""
    parser.add_argument("--env", required=True, metavar="ID", help=f"{env_help}; MODULE:ID imports MODULE first")
    add_gym_packages_argument(parser, packages_help)


def add_gym_packages_argument(parser: argparse.ArgumentParser, extra_help: str = "") -> None:
    """`--gym-packages MODULE [MODULE ...]`, as in RL Zoo: modules imported first so that their envs register."""
    parser.add_argument(
        "--gym-packages",
        nargs="+",
        action="extend",
        default=[],
        metavar="MODULE",
        help="modules to import first, so that the envs they register are known (as RL Zoo's --gym-packages)"
        + extra_help,
    )


def parse_env_kwargs(text: str | None) -> dict[str, Any]:
    """The `--env-kwargs` JSON object as a dict ({} without one); CliError if it is not a JSON object."""
    if not text:
        return {}
    try:
        kwargs = json.loads(text)
    except json.JSONDecodeError as error:
        raise CliError(f"--env-kwargs must be a JSON object, e.g. '{{\"exploring_starts\": true}}' ({error})") from None
    if not isinstance(kwargs, dict):
        raise CliError("--env-kwargs must be a JSON object, e.g. '{\"exploring_starts\": true}'")
    return kwargs


# --------------------------------------------------------------------------------------- gym packages
def merge_packages(*groups: Iterable[str] | None) -> list[str]:
    """The modules of all groups in order, each once (a model's recorded ones, then the command line's)."""
    merged: list[str] = []
    for group in groups:
        for package in group or ():
            if package not in merged:
                merged.append(package)
    return merged


def import_packages(packages: Iterable[str] | None, origin: str = "--gym-packages") -> None:
    """Import gym packages so that their envs register; a CliError names the one that fails and where it came from."""
    for package in packages or ():
        try:
            import_gym_packages([package])
        except ImportError as error:
            raise CliError(f"{_one_line(error)} ({origin}); {INSTALL_HINT}") from None
        except Exception as error:  # the module itself raised while importing
            raise CliError(
                f"cannot import gym package {package!r} ({origin}): {type(error).__name__}: {_one_line(error)}"
            ) from None


# -------------------------------------------------------------------------------------------- env ids
def check_env_id(env_id: str) -> None:
    """A one-line CliError for an id nobody registered, or a `module:Id` whose module fails or does not register it.

    A bare id is looked up after importing `envs` (the grid worlds) and whatever `--gym-packages` imported.
    """
    module, name = split_id(env_id)
    if module is not None:
        try:
            importlib.import_module(module)
        except Exception as error:
            raise CliError(
                f"env id {env_id!r}: cannot import its module {module!r} ({type(error).__name__}: "
                f"{_one_line(error)}); {INSTALL_HINT}"
            ) from None
    try:
        env_spec(env_id)
    except gym.error.Error as error:
        if module is not None:
            raise CliError(
                f"unknown env id {env_id!r}: importing {module!r} does not register {name!r} ({_one_line(error)}); "
                "check the id, or give the module that registers it (--gym-packages MODULE, or MODULE:ID)"
            ) from None
        raise CliError(
            f"unknown env id {env_id!r} ({_one_line(error)}); if a package registers it, pass --gym-packages "
            f"MODULE, or give the id as MODULE:{name}"
        ) from None


def need_package(module: str, option: str, hint: str) -> None:
    """A CliError when `module` (which `option` needs) is not installed; `hint` says how to install it."""
    if importlib.util.find_spec(module) is None:
        raise CliError(f"{option} needs {module}, which is not installed: {hint}")


# --------------------------------------------------------------------------------------- output paths
def output_file(path: str, option: str, suffix: str = "") -> Path:
    """Where `option` will write a file, checked before any work starts; creates nothing.

    `suffix` is added to a name without one (as SB3's `save` adds ".zip"). The target must not be a folder,
    nor a read-only file, and its folder must exist or be creatable, and be writable.
    """
    given = _non_empty(path, option)
    target = Path(f"{path}{suffix}") if suffix and not given.suffix else given
    with _os_errors(option, path):
        for folder in dict.fromkeys((given, target)):
            if folder.is_dir():
                raise CliError(
                    f"{option} {path}: {folder} is a folder, where a file is to be written; give a file name (in it, "
                    "or beside it)"
                )
        _check_replaceable(target, option, path)
        _check_creatable(target, option, path)
    return target


def output_dir(path: str, option: str, files: Iterable[str] = ()) -> Path:
    """The folder `option` will write into (the `files` in it), checked before any work starts; creates nothing.

    It must not be a file, and it must exist and be writable, or be creatable; none of `files` may be a folder.
    """
    target = _non_empty(path, option)
    with _os_errors(option, path):
        if target.exists() and not target.is_dir():
            raise CliError(f"{option} {path}: it is a file, where a folder is needed")
        if not target.is_dir():
            _check_creatable(target, option, path)
            return target
        for name in files:
            if (target / name).is_dir():
                raise CliError(f"{option} {path}: {target / name} is a folder, where a file is to be written")
            _check_replaceable(target / name, option, path)
        _check_writable(target, option, path)
    return target


def _non_empty(path: str, option: str) -> Path:
    if not path or not path.strip():
        raise CliError(f"{option} needs a path, got an empty one")
    return Path(path)


@contextmanager
def _os_errors(option: str, path: str) -> Iterator[None]:
    """Turn an OSError or ValueError of a path check (a name too long, a NUL byte) into a CliError."""
    try:
        yield
    except (OSError, ValueError) as error:
        reason = error.strerror if isinstance(error, OSError) and error.strerror else _one_line(error)
        raise CliError(f"{option} {path}: {reason}") from None


def _check_replaceable(target: Path, option: str, path: str) -> None:
    if target.exists() and not os.access(target, os.W_OK):
        raise CliError(f"{option} {path}: {target} is read-only; make it writable or give another path")


def _check_creatable(target: Path, option: str, path: str) -> None:
    """`target` (a file or a folder) can be made: neither it nor a missing folder above it is a broken link, and
    the nearest existing folder above it is writable. (A name longer than the file system allows already fails in
    `stat`: `_os_errors` reports it.)
    """
    folder = target
    while True:
        if folder.is_symlink() and not folder.exists():
            raise CliError(f"{option} {path}: {folder} is a broken symbolic link")
        folder = folder.parent
        if folder.exists() or folder.parent == folder:
            break
    if not folder.is_dir():
        raise CliError(f"{option} {path}: {folder} is a file, not a folder; give a path in a folder")
    _check_writable(folder, option, path)


def _check_writable(folder: Path, option: str, path: str) -> None:
    """Write and remove a probe file in `folder` (the mode bits do not tell: root, read-only mounts, /proc)."""
    try:
        handle, probe = tempfile.mkstemp(prefix=".sb3-mc-write-check-", dir=folder)
    except OSError as error:
        raise CliError(
            f"{option} {path}: cannot write in {folder} ({error.strerror or error}); give a path in a folder you "
            "can write to"
        ) from None
    os.close(handle)
    os.unlink(probe)


# ------------------------------------------------------------------------------------------ env counts
def check_python_env_count(n_envs: int, build: Callable[[int], Any], what: str, option: str = "--n-envs") -> None:
    """Refuse `n_envs` Python envs (a DummyVecEnv) that are too many, or that would not fit in memory.

    `build(k)` makes a VecEnv of k envs (with a `close`); a small one is built to measure what an env takes.
    """
    if n_envs > MAX_PYTHON_ENVS:
        raise CliError(
            f"{option} {n_envs:,}: {what} envs run in a DummyVecEnv, one Python env after the other; allowed: at "
            f"most {MAX_PYTHON_ENVS:,}"
        )
    if n_envs <= SAMPLE_ENVS:
        return
    sample, size = _traced(lambda: build(SAMPLE_ENVS))
    sample.close()
    per_env = max(size // SAMPLE_ENVS, 1)
    need, limit = per_env * n_envs, memory.usable_bytes()
    if need > limit:
        raise CliError(
            f"{option} {n_envs:,}: {n_envs:,} {what} envs would need about {need:,} bytes ({_gib(need)}, "
            f"{per_env:,} bytes each), more than the {_gib(limit)} this machine can spare (half of the memory "
            f"available); allowed: at most about {limit // per_env:,}"
        )


def _traced(build: Callable[[], Any]) -> tuple[Any, int]:
    """What `build()` returns, and the bytes it allocated and kept (tracemalloc)."""
    tracing = tracemalloc.is_tracing()
    if not tracing:
        tracemalloc.start()
    try:
        before = tracemalloc.get_traced_memory()[0]
        result = build()
        return result, tracemalloc.get_traced_memory()[0] - before
    finally:
        if not tracing:
            tracemalloc.stop()


def _gib(n_bytes: float) -> str:
    return f"{n_bytes / 2**30:,.1f} GiB"


# ------------------------------------------------------------------------------------------- running
def run_command(args: argparse.Namespace) -> int:
    """Run a parsed command (`args.func`) and turn bad input into one line on stderr and an exit code.

    CliError: 2; ImportError / OSError / MemoryError: 1; KeyboardInterrupt: 130.
    """
    try:
        return args.func(args)
    except CliError as error:
        _report(args.command, error)
        return 2
    except MemoryError:
        _report(args.command, "out of memory; ask for less (fewer envs, a smaller env)")
        return 1
    except BrokenPipeError:
        _quiet_stdout()  # the reader went away (`sb3-mc show m | head`): stop without a word, as Unix tools do
        return 1
    except (ImportError, OSError) as error:
        _report(args.command, error)
        return 1
    except KeyboardInterrupt:
        print(f"sb3-mc {args.command}: interrupted", file=sys.stderr)
        return 130


def show_warnings_as_lines(prog: str) -> None:
    """Print each warning as `prog: warning: message` on stderr, without Python's file name and source line."""

    def show(message: Warning | str, category: type[Warning], *_args: Any, **_kwargs: Any) -> None:
        print(f"{prog}: warning: {_one_line(message)}", file=sys.stderr)

    warnings.showwarning = show


def _quiet_stdout() -> None:
    """Point stdout at /dev/null, so that the interpreter's last flush does not hit the closed pipe again."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError, AttributeError):  # stdout is no real file (captured, or already closed)
        pass


def _report(command: str, error: BaseException | str) -> None:
    print(f"sb3-mc {command}: error: {_one_line(error)}", file=sys.stderr)
