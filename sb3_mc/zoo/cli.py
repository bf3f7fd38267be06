"""`sb3-mc-zoo train|enjoy ...` (also `python -m sb3_mc.zoo`): RL Zoo's own train and enjoy, with "mc" registered.

All of RL Zoo's options work as RL Zoo has them (its `--help` lists them); the options are handed to it unchanged,
with three additions:

- `--algo` defaults to `mc` (`--algo ppo` and RL Zoo's other algorithms still work);
- with mc, `train`'s `--conf-file` defaults to the packaged hyperparameters (`sb3_mc/zoo/defaults.py`), as RL Zoo
  reads `hyperparams/<algo>.yml` for its own algorithms, and `enjoy`'s `-f` to `logs`, where train puts its runs
  (RL Zoo's enjoy looks in `rl-trained-agents` and then tries to download the model from the Hugging Face hub);
- `--env MODULE:ID` imports MODULE and runs as `--env ID --gym-packages MODULE`: RL Zoo looks the id up in
  Gymnasium's registry as given, so train rejects `envs:GridWorld4x3-v0` and enjoy fails on it, while the bare
  id and `--gym-packages` work in RL Zoo's processes (its SubprocVecEnv workers make the env from the registered
  spec, whose entry point names the module). Run folders are named by the bare id either way.

The defaults go first and the rewritten `--env` last, so that an option given on the command line wins.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

from sb3_mc.cli.shared import CliError, check_env_id, import_packages, merge_packages
from sb3_mc.common.env_ids import split_id
from sb3_mc.zoo import defaults
from sb3_mc.zoo.registry import ALGO, register

PROG = "sb3-mc-zoo"
COMMANDS = ("train", "enjoy")
TRAIN_FOLDER = "logs"  # RL Zoo train's default -f
DEFAULTS_FILE = defaults.__file__
USAGE = f"""usage: {PROG} {{train,enjoy}} [RL Zoo options]   (also: python -m sb3_mc.zoo ...)

RL Zoo's train and enjoy with MonteCarloControl registered as "mc" (RL Zoo's Optuna sampler included).
  {PROG} train --env GridWorld4x3-v0 -f runs/zoo --eval-freq 50000 --save-freq 100000
  {PROG} enjoy --env GridWorld4x3-v0 -f runs/zoo --no-render -n 1000 [--load-best | --load-checkpoint STEPS]
  {PROG} train --env GridWorld4x3-v0 -f runs/zoo -optimize --n-trials 20 -n 100000
`--algo` defaults to mc; with mc, train's `--conf-file` defaults to mc's packaged hyperparameters and enjoy's
`-f` to logs (train's). `--env MODULE:ID` is taken as `--env ID --gym-packages MODULE`.
`{PROG} train --help` lists RL Zoo's options."""


def _known_options(options: Sequence[str]) -> argparse.Namespace | None:
    """The options this wrapper looks at, parsed as RL Zoo would; None if they are malformed (RL Zoo says how)."""
    parser = argparse.ArgumentParser(add_help=False, exit_on_error=False)
    parser.add_argument("--algo")
    parser.add_argument("--env")
    parser.add_argument("--gym-packages", nargs="+", default=[])
    parser.add_argument("-f", "--folder")
    parser.add_argument("--exp-id", type=int, default=0)
    parser.add_argument("-i", "--trained-agent", default="")
    try:
        known, _ = parser.parse_known_args(list(options))
    except argparse.ArgumentError:
        return None
    return known


def zoo_arguments(command: str, options: Sequence[str]) -> list[str]:
    """RL Zoo's command line for `command`: the options with mc's defaults before them and `--env ID` after them.

    A default comes first so that the same option given on the command line, spelt in any way RL Zoo accepts, wins.

    Imports the gym packages and the module of `--env MODULE:ID`; CliError (one line) if one cannot be imported
    or the env id is unknown (RL Zoo would stop with a traceback).
    """
    known = _known_options(options)
    prefix = ["--algo", ALGO]
    if known is None:
        return [*prefix, *options]
    if (known.algo or ALGO) == ALGO:
        prefix += ["--conf-file", DEFAULTS_FILE] if command == "train" else ["-f", TRAIN_FOLDER]
    import_packages(known.gym_packages)
    if known.env:
        check_env_id(known.env)
    module, name = split_id(known.env) if known.env else (None, known.env)
    if module is None:
        return [*prefix, *options]
    import_packages([module], origin=f"--env {known.env}")
    return [*prefix, *options, "--env", name, "--gym-packages", *merge_packages(known.gym_packages, [module])]


def check_paths(command: str, options: Sequence[str]) -> None:
    """CliError (one line) for a path RL Zoo would stop on with an assertion's traceback: mc's enjoy pointed at a
    folder without mc runs or at a run (`--exp-id N`) that is not there, or train's `-i` that is no .zip file."""
    known = _known_options(options)
    if known is None or (known.algo or ALGO) != ALGO:
        return
    if command == "train":
        agent = known.trained_agent
        if agent and not (agent.endswith(".zip") and Path(agent).is_file()):
            raise CliError(f"-i {agent}: no such saved model (give the .zip file a run wrote, e.g. its best_model.zip)")
        return
    folder = Path(known.folder or TRAIN_FOLDER)
    if not (folder / ALGO).is_dir():
        raise CliError(
            f"-f {folder}: it holds no {ALGO} runs (no folder {folder / ALGO}); train writes them there: "
            f"{PROG} train --env ID -f {folder}"
        )
    if known.env and known.exp_id > 0:
        run = folder / ALGO / f"{split_id(known.env)[1]}_{known.exp_id}"
        if not run.is_dir():
            runs = sorted(p.name for p in (folder / ALGO).glob(f"{split_id(known.env)[1]}_*") if p.is_dir())
            raise CliError(f"--exp-id {known.exp_id}: no run {run}; the runs there: {', '.join(runs) or 'none'}")


def _script(command: str) -> Callable[[], None]:
    if command == "train":
        from rl_zoo3.train import train

        return train
    from rl_zoo3.enjoy import enjoy

    return enjoy


def main(argv: Sequence[str] | None = None) -> int:
    """Run `train` or `enjoy` of RL Zoo with "mc" registered; 0 when it finishes, 1 or 2 with one line on stderr."""
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] in ("-h", "--help"):
        print(USAGE, file=sys.stdout if args else sys.stderr)
        return 0 if args else 2
    command, options = args[0], args[1:]
    if command not in COMMANDS:
        print(f"{PROG}: error: unknown command {command!r}; use one of {', '.join(COMMANDS)}", file=sys.stderr)
        return 2
    try:
        register()
        zoo_options = zoo_arguments(command, options)
        check_paths(command, options)
        script = _script(command)
    except CliError as error:
        print(f"{PROG} {command}: error: {error}", file=sys.stderr)
        return 2
    except ImportError as error:
        print(f"{PROG} {command}: error: {error}", file=sys.stderr)
        return 1
    saved_argv = sys.argv
    sys.argv = [f"{PROG} {command}", *zoo_options]
    try:
        script()
    finally:
        sys.argv = saved_argv
    return 0
