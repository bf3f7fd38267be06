"""What `sb3-mc` and `sb3-mc compare` share: one-line errors, env ids, `--env-kwargs` and `--gym-packages`.

Both command modules import this one (and not each other's helpers), so that `sb3_mc.cli` can import
`sb3_mc.compare.cli` at module level without an import circle.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
from collections.abc import Iterable
from typing import Any

import gymnasium as gym

from sb3_mc.common.env_ids import env_spec, import_gym_packages, split_id

__all__ = [
    "CliError",
    "add_env_arguments",
    "add_gym_packages_argument",
    "check_env_id",
    "import_packages",
    "merge_packages",
    "parse_env_kwargs",
    "run_command",
]

INSTALL_HINT = "install it, or put its folder on PYTHONPATH"


class CliError(Exception):
    """A problem with the command's input, reported as one line without a traceback."""


def _one_line(error: BaseException) -> str:
    text = " ".join(str(error).split())
    return text or type(error).__name__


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


# ------------------------------------------------------------------------------------------- running
def run_command(args: argparse.Namespace) -> int:
    """Run a parsed command (`args.func`) and turn bad input into one line on stderr and an exit code.

    CliError: 2; ImportError / OSError: 1; KeyboardInterrupt: 130.
    """
    try:
        return args.func(args)
    except CliError as error:
        print(f"sb3-mc {args.command}: error: {error}", file=sys.stderr)
        return 2
    except (ImportError, OSError) as error:
        print(f"sb3-mc {args.command}: error: {error}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"sb3-mc {args.command}: interrupted", file=sys.stderr)
        return 130
