"""The `sb3-mc` command line: train, show, evaluate and compare Monte Carlo models (also `python -m sb3_mc`).

One module per command (`train`, `show`, `evaluate`; `compare` is the package `sb3_mc.cli.compare`), loaded when its
command runs, so that `--help` and bad input answer without loading the algorithms' modules. Beside them:

- `shared`: errors, argument types and the input checks of every command (also compare's and the zoo's);
- `env_factory`: the envs the commands make, one training-env factory for `train` and `compare`;
- `exact`: the one exact (dynamic-programming) evaluator of `train`, `show` and `compare`;
- `models`: loading a saved model with the env it was trained on;
- `model_view`: the text and pictures of a model that `train` and `show` print and draw;
- `unvisited_states`: the states training never visited, as `show` and `evaluate` report them.

`build_parser` imports `sb3_mc.cli.compare.cli` (for the compare subcommand's options) when it runs, as it does the
other commands' modules, so that `import sb3_mc.cli` stays light.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Callable
from typing import Any

from sb3_mc.cli.shared import (
    RECORDED_PACKAGES,
    ArgumentParser,
    CliError,
    add_env_arguments,
    add_gym_packages_argument,
    integer,
    number,
    positive_int,
    run_command,
    seed,
    show_warnings_as_lines,
)

__all__ = ["CliError", "build_parser", "describe", "load_model", "main", "make_train_env"]

ALGOS = ("mc", "mc-off-policy", "mc-prediction")

# Names of the command modules that `from sb3_mc.cli import ...` reaches (loaded on first use).
_LAZY = {
    "describe": "model_view",
    "load_model": "models",
    "make_eval_env": "env_factory",
    "make_train_env": "env_factory",
}


def __getattr__(name: str) -> Any:
    """`sb3_mc.cli.describe`, `load_model`, `make_train_env` and `make_eval_env`, from their modules."""
    if name in _LAZY:
        return getattr(importlib.import_module(f"sb3_mc.cli.{_LAZY[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _command(module: str, function: str) -> Callable[[argparse.Namespace], int]:
    """The function that runs a command, importing its module only when the command runs."""

    def run(args: argparse.Namespace) -> int:
        return getattr(importlib.import_module(f"sb3_mc.cli.{module}"), function)(args)

    return run


def build_parser() -> argparse.ArgumentParser:
    """The parser of `sb3-mc` and its commands train, show, evaluate and compare."""
    parser = ArgumentParser(prog="sb3-mc", description="Monte Carlo methods for Stable-Baselines3.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    train = sub.add_parser("train", help="train a model and save it")
    add_env_arguments(train, "env id (Gymnasium's, GridWorld4x3-v0 / GridWorld-v0, or one --gym-packages registers)")
    train.add_argument(
        "--algo",
        choices=ALGOS,
        default="mc",
        help="mc: control; mc-off-policy: off-policy control (weighted importance sampling); mc-prediction: V of a "
        "policy",
    )
    train.add_argument("--timesteps", type=positive_int, default=200_000)
    train.add_argument("--n-envs", type=positive_int, default=1)
    train.add_argument("--seed", type=seed, default=None, help=f"0 to {2**32 - 1}")
    train.add_argument("--gamma", type=number, default=1.0)
    train.add_argument("--alpha", type=number, default=None, help="constant step size (default: sample averages)")
    train.add_argument(
        "--recency", type=integer, default=None, help="recency weight of the averages, 0-20 (mc: from the env's size)"
    )
    train.add_argument(
        "--epsilon", type=number, default=None, help="epsilon-soft exploration (mc: default 0; mc-off-policy: 0.1)"
    )
    train.add_argument(
        "--behaviour",
        choices=("epsilon_greedy", "uniform"),
        default=None,
        help="mc-off-policy: the soft policy that acts (default epsilon_greedy)",
    )
    train.add_argument("--every-visit", action="store_true", help="every-visit instead of first-visit returns")
    train.add_argument("--no-exploring-starts", action="store_true", help="start where the env starts")
    train.add_argument(
        "--start-rule",
        choices=("uniform", "racing"),
        default=None,
        help="mc: where exploring starts start (default uniform; racing: where the doubt is)",
    )
    train.add_argument(
        "--no-cut-loops",
        action="store_true",
        help="mc: step greedy loops of a deterministic env to the time limit instead of ending them where they close",
    )
    train.add_argument(
        "--policy", default=None, help="mc-prediction: 'optimal' (by DP, the default), 'random', or a saved mc model"
    )
    train.add_argument("--env-kwargs", default=None, help="JSON object of env kwargs")
    train.add_argument("--save", default=None, help="where to save the model (.zip)")
    train.add_argument("--tensorboard", default=None, help="tensorboard log folder")
    train.add_argument("--log-dir", default=None, help="write progress.csv and learning_curves.png there")
    train.add_argument("--log-interval", type=positive_int, default=1000, help="episodes between log rows")
    train.add_argument("--no-progress", action="store_true", help="no progress bar")
    train.add_argument("--verbose", type=integer, default=0)
    train.set_defaults(func=_command("train", "cmd_train"))

    show = sub.add_parser("show", help="print a saved model's policy and values")
    show.add_argument("path")
    show.add_argument("--png", default=None, help="also save a picture there")
    add_gym_packages_argument(show, RECORDED_PACKAGES)
    show.set_defaults(func=_command("show", "cmd_show"))

    evaluate = sub.add_parser("evaluate", help="mean and std of the return of a saved model")
    evaluate.add_argument("path")
    evaluate.add_argument("--episodes", type=positive_int, default=100)
    evaluate.add_argument("--seed", type=seed, default=0, help=f"seed of the env's first reset (0 to {2**32 - 1})")
    evaluate.add_argument(
        "--stochastic",
        action="store_true",
        help="sample the epsilon-soft policy (a prediction model of action probabilities always samples them)",
    )
    add_gym_packages_argument(evaluate, RECORDED_PACKAGES)
    evaluate.set_defaults(func=_command("evaluate", "cmd_evaluate"))

    from sb3_mc.cli.compare.cli import add_parser as add_compare_parser

    add_compare_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """`sb3-mc`: parse the command line and run the command; bad input is one line on stderr and exit code 2."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if argv is None:  # run as a command (not called from Python): a warning is a line, not a source listing
        show_warnings_as_lines(f"sb3-mc {args.command or ''}".rstrip())
    if args.command is None:
        print(
            "sb3-mc: error: a command is needed: train, show, evaluate or compare (see sb3-mc --help)", file=sys.stderr
        )
        return 2
    return run_command(args)
