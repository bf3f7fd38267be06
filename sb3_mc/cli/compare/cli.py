"""`sb3-mc compare`: MonteCarloControl against PPO, DQN or any SB3 algorithm on a tabular env, over seeds, in parallel.

    sb3-mc compare --env GridWorld4x3-v0 --algos mc ppo dqn --seeds 3 --timesteps 200000 --out runs/compare

`--algos` takes the names of `sb3_mc.cli.compare.algorithms.ALGOS` (mc, mc-off-policy, Stable-Baselines3's and
sb3-contrib's algorithms in lower case: a2c, qrdqn, trpo, ...) and any `BaseAlgorithm` subclass as `module:Class`.

An env that another package registers is named as with `train`: `--gym-packages MODULE` (this process and
every run import MODULE first: local workers and Ray tasks are fresh processes) or `--env MODULE:ID`.

`add_parser(subparsers)` adds the subcommand to an argparse parser (`func=run_compare_command`);
`python -m sb3_mc.compare ...` runs the same command on its own. This module holds the options only, so
that `sb3-mc --help` and bad options answer without loading torch; the command itself is
`sb3_mc.cli.compare.command`.

The defaults are `sb3_mc.cli.compare.config.DEFAULT_CONFIG`; a `--config` YAML file updates them key by key:

    gamma: 1.0                 # one discount for every algorithm and for the DP optimum (default 0.999)
    mc:
      n_envs: 64               # envs per run (mc 16, ppo 4, dqn 1)
      recency: 0               # any MonteCarloControl argument
    ppo:
      learning_rate: lin_3e-4  # "lin_<x>": a linear schedule from x to 0
      ent_coef: null           # null: drop the default, SB3's own applies
      policy_kwargs: {net_arch: [32], activation_fn: relu}
    dqn:
      reward_scale: 1.0        # training rewards times this (deep algorithms)
    a2c:
      n_steps: 16              # every algorithm has a section of its own
    "my_package:MyAlgo":       # and so has a module:Class one
      n_envs: 2
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from sb3_mc.cli.compare.config import ALGOS, DEFAULT_ALGOS, DEFAULT_CONFIG
from sb3_mc.cli.shared import ArgumentParser, add_env_arguments, positive_int, run_command

__all__ = ["add_arguments", "add_parser", "build_parser", "main", "run_compare_command"]

DESCRIPTION = """\
Train every (algorithm, seed) pair with Stable-Baselines3 on one tabular env and compare them: mc is
MonteCarloControl with exploring starts; ppo, dqn, a2c and the other Stable-Baselines3 and sb3-contrib
algorithms (sb3-contrib: pip install 'sb3-mc[contrib]'), or a BaseAlgorithm subclass given as module:Class,
learn on one-hot observations. At every checkpoint the greedy policy is scored exactly against the
dynamic-programming optimum (envs with a model) and by evaluate_policy. OUT gets runs.csv, curves.png,
summary.md and settings.json (what the rows were made with), each written whole or not at all. An OUT that
holds files already is refused unless --overwrite (start afresh) or --resume (keep the finished runs of the same
settings and run the missing ones) is given."""

CONFIG_HELP = (
    "YAML file updating the defaults: top-level `gamma` (all algorithms, default "
    f"{DEFAULT_CONFIG['gamma']}) and one section per algorithm (mc, ppo, a2c, ..., module:Class) with `n_envs`, "
    "`reward_scale` "
    '(training rewards times this) and constructor arguments; "lin_<x>" is a linear schedule from x to 0; '
    "null removes a default"
)


def add_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """The options of `compare` (used by the sb3-mc subcommand and by `python -m sb3_mc.compare`)."""
    add_env_arguments(
        parser,
        "a tabular env id (GridWorld4x3-v0, FrozenLake-v1, Blackjack-v1)",
        "; every run imports them too (workers are fresh processes)",
    )
    parser.add_argument(
        "--algos",
        nargs="+",
        default=list(DEFAULT_ALGOS),
        metavar="ALGO",
        help=(
            f"algorithms among {', '.join(ALGOS)}, or a BaseAlgorithm subclass as module:Class "
            f"(default: {' '.join(DEFAULT_ALGOS)})"
        ),
    )
    parser.add_argument("--seeds", type=positive_int, default=3, help="seeds 0..N-1 for every algorithm (3)")
    parser.add_argument("--timesteps", type=positive_int, required=True, help="env steps per run")
    parser.add_argument(
        "--eval-every", type=positive_int, default=None, metavar="K", help="checkpoint every K env steps (T/20)"
    )
    parser.add_argument("--eval-episodes", type=positive_int, default=100, metavar="E", help="episodes per checkpoint")
    parser.add_argument(
        "--workers", type=positive_int, default=None, help="parallel runs (min(cores, runs); 1 runs in this process)"
    )
    parser.add_argument("--backend", choices=("local", "ray"), default="local", help="local processes or Ray tasks")
    parser.add_argument("--ray-address", default=None, help="Ray cluster address (default: start a local Ray)")
    parser.add_argument("--config", default=None, metavar="FILE", help=CONFIG_HELP)
    parser.add_argument("--env-kwargs", default=None, metavar="JSON", help="JSON object of env kwargs")
    parser.add_argument("--out", required=True, metavar="DIR", help="output folder (runs.csv, curves.png, summary.md)")
    parser.add_argument(
        "--overwrite",
        action="store_true",
        help="--out may hold an earlier comparison: start afresh (its files are replaced as the new ones are written)",
    )
    parser.add_argument(
        "--resume",
        action="store_true",
        help="--out may hold an earlier comparison with the same settings: keep its finished runs, run the others",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    return parser


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the `compare` subcommand to an argparse subparsers object; its `func` is `run_compare_command`."""
    parser = subparsers.add_parser(
        "compare",
        help="compare mc with ppo, dqn or any SB3 algorithm over seeds (CSV, curves, summary)",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_arguments(parser)
    parser.set_defaults(func=run_compare_command)
    return parser


def build_parser(prog: str = "python -m sb3_mc.compare") -> argparse.ArgumentParser:
    parser = ArgumentParser(prog=prog, description=DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(parser)
    parser.set_defaults(func=run_compare_command, command="compare")
    return parser


def run_compare_command(args: argparse.Namespace) -> int:
    """Run `sb3-mc compare` with parsed arguments (`sb3_mc.cli.compare.command`, loaded when a comparison runs)."""
    from sb3_mc.cli.compare.command import run_compare_command as run

    return run(args)


def main(argv: list[str] | None = None) -> int:
    """`python -m sb3_mc.compare`: `sb3-mc compare` with the command line's error handling."""
    args = build_parser().parse_args(sys.argv[1:] if argv is None else argv)
    return run_command(args)
