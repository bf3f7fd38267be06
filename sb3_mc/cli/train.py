"""`sb3-mc train`: check every input, train a model, save it and its log (also after Ctrl-C), and print it."""

from __future__ import annotations

import argparse
import contextlib
import io
import sys
from pathlib import Path
from typing import Any, cast

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from sb3_mc.cli.env_factory import make_eval_env, make_train_env
from sb3_mc.cli.exact import ExactEvaluator, optimum
from sb3_mc.cli.model_view import describe
from sb3_mc.cli.models import load_model
from sb3_mc.cli.shared import (
    PLOTS_HINT,
    CliError,
    check_env_id,
    error_text,
    import_packages,
    merge_packages,
    need_package,
    output_dir,
    output_file,
    parse_env_kwargs,
)

__all__ = ["LOG_FILES", "cmd_train", "make_model", "prediction_target"]

LOG_FILES = ("progress.csv", "learning_curves.png")


def prediction_target(spec: str, env: gym.Env, gamma: float, gym_packages: list[str]) -> np.ndarray:
    """The policy that `--algo mc-prediction` evaluates: optimal (by DP), random, or a saved control model.

    "random" is the equiprobable policy as a table of action probabilities, so that the model keeps it when saved
    (`show` compares with its exact values, `evaluate` plays it); the model's seed draws its actions."""
    from sb3_mc.common.tabular_spaces import StateIndexer, check_tabular_spaces

    try:  # before the action space is read as Discrete
        check_tabular_spaces(env.observation_space, env.action_space)
    except ValueError as error:
        raise CliError(f"cannot train on {env.spec.id if env.spec else env}: {error}") from None
    if spec == "random":
        n_actions = int(cast(spaces.Discrete, env.action_space).n)
        return np.full((StateIndexer(env.observation_space).n_states, n_actions), 1.0 / n_actions)
    if spec == "optimal":
        try:
            exact = ExactEvaluator(env, gamma)
            if not exact.has_model:
                raise ValueError(exact.why_no_model)
            best = exact.solution.policy
        except (ValueError, RuntimeError) as error:
            raise CliError(f"--policy optimal needs a model of the env: {error}") from None
        return best + int(cast(spaces.Discrete, env.action_space).start)  # the evaluated policy holds the env's actions
    candidates = [spec] if spec.endswith(".zip") else [spec, f"{spec}.zip"]
    if not any(Path(candidate).exists() for candidate in candidates):
        raise CliError(
            f"--policy {spec}: not 'optimal', 'random' or a saved model file (no file {' nor '.join(candidates)})"
        )
    model, _, _ = load_model(spec, gym_packages)
    if not hasattr(model, "greedy_policy"):
        raise CliError(
            f"--policy {spec}: a MonteCarloControl model is needed (or an OffPolicyMonteCarloControl), got "
            f"{type(model).__name__}"
        )
    return model.greedy_policy.copy() + int(model.action_space.start)


def cmd_train(args: argparse.Namespace) -> int:
    """Train and save a model; every input (outputs, options, env, hyperparameters) is checked before training."""
    save = output_file(args.save, "--save", suffix=".zip") if args.save is not None else None
    log_dir = output_dir(args.log_dir, "--log-dir", LOG_FILES) if args.log_dir is not None else None
    tensorboard = output_dir(args.tensorboard, "--tensorboard") if args.tensorboard is not None else None
    _check_distinct_outputs(save, log_dir, tensorboard)
    _check_train_options(args)
    gym_packages = merge_packages(args.gym_packages)
    import_packages(gym_packages)
    check_env_id(args.env)
    env_kwargs = parse_env_kwargs(args.env_kwargs)
    with contextlib.redirect_stdout(io.StringIO()):  # SB3's "Using cpu device" (--verbose) once, for the real model
        make_model(args, None)  # the hyperparameters, checked without an env
    env = make_eval_env(args.env, env_kwargs)
    target = None
    if args.algo == "mc-prediction":
        target = prediction_target(args.policy or "optimal", env, args.gamma, gym_packages)
    vec_env = make_train_env(args.env, env_kwargs, args.n_envs, args.seed, not args.no_exploring_starts)
    model = make_model(args, vec_env, target)
    model.env_id, model.env_kwargs, model.gym_packages = args.env, env_kwargs, gym_packages
    if log_dir is not None:
        model.set_logger(training_logger(log_dir, tensorboard, args.verbose, type(model).__name__))
    envs_text = f"{args.n_envs} env" + ("s" if args.n_envs != 1 else "")
    print(f"training {type(model).__name__} on {args.env} ({envs_text}) for {args.timesteps:,} steps")
    interrupted = False
    try:
        model.learn(args.timesteps, progress_bar=not args.no_progress, log_interval=args.log_interval)
    except KeyboardInterrupt:
        interrupted = True
    # What was learnt is written before anything else can fail (printing solves the env by DP, which a large
    # env may not fit in memory for) and also after Ctrl-C.
    _keep_results(model, save, log_dir, interrupted)
    if interrupted:
        return 130
    print(f"{model.num_timesteps:,} steps, {_episodes(model)}\n")
    print(describe(model, env, optimum(env, float(model.gamma))))
    return 0


def _episodes(model: Any) -> str:
    """The episodes of a fresh model's training, with those sb3-mc ended because the policy looped."""
    text = f"{model._episode_num:,} episodes"
    cut, loops = getattr(model, "_long_cuts", 0), getattr(model, "_loops_ended", 0)
    if cut > 0 and model._episode_cut is not None:
        text += (
            f" ({cut:,} of them cut at {model._episode_cut:,} steps: the env has no time limit and the policy looped)"
        )
    if loops > 0:
        text += f" ({loops:,} of them greedy loops, ended where they closed and counted to the time limit)"
    return text


def _keep_results(model: Any, save: Path | None, log_dir: Path | None, interrupted: bool) -> None:
    """Save the model and the training log (atomically), and say where; after Ctrl-C say what was kept."""
    stopped = f"interrupted after {model.num_timesteps:,} steps ({_episodes(model)})"
    if save is not None:
        model.save(save)
        print(f"saved to {save}" + (f" ({stopped}: what was learnt so far)" if interrupted else ""))
    if log_dir is not None:
        model.dump_logs()
        from sb3_mc import plots

        curves = plots.save_learning_curves(log_dir / "progress.csv", log_dir / "learning_curves.png")
        print(f"training log in {log_dir / 'progress.csv'}, learning curves in {curves}")
    if interrupted:
        kept = "; the model is saved" if save is not None else "; nothing was saved (no --save)"
        print(f"sb3-mc train: {stopped}{kept}", file=sys.stderr)


def _check_distinct_outputs(save: Path | None, log_dir: Path | None, tensorboard: Path | None) -> None:
    """The model file is neither one of the log folders nor a file that --log-dir writes."""
    taken: dict[Path, str] = {}
    if log_dir is not None:
        taken.update({path.resolve(): "--log-dir" for path in (log_dir, *(log_dir / name for name in LOG_FILES))})
    if tensorboard is not None:
        taken[tensorboard.resolve()] = "--tensorboard"
    option = taken.get(save.resolve()) if save is not None else None
    if option is not None:
        raise CliError(f"--save {save} is where {option} writes; give them different paths")


def _check_train_options(args: argparse.Namespace) -> None:
    """Options that contradict each other or the algorithm, and packages that outputs need."""
    if args.algo != "mc-prediction" and args.policy is not None:
        raise CliError(
            f"--policy is for --algo mc-prediction (the policy whose values it estimates); {args.algo} learns its own"
        )
    if args.behaviour is not None and args.algo != "mc-off-policy":
        raise CliError("--behaviour is for --algo mc-off-policy (the soft policy that acts)")
    if args.algo == "mc-off-policy" and args.alpha is not None:
        raise CliError("--alpha is not for --algo mc-off-policy (it averages by weighted importance sampling)")
    if args.algo == "mc-prediction" and args.epsilon is not None:
        raise CliError(
            "--epsilon is for --algo mc or mc-off-policy (epsilon-soft behaviour); mc-prediction follows the given "
            "--policy"
        )
    if args.start_rule is not None and args.algo != "mc":
        raise CliError(f"--start-rule is for --algo mc (exploring starts of control), not --algo {args.algo}")
    if args.no_cut_loops and args.algo != "mc":
        raise CliError(f"--no-cut-loops is for --algo mc (the greedy loops of control), not --algo {args.algo}")
    if args.alpha is not None and args.recency is not None:
        raise CliError(
            "--alpha (a constant step size) and --recency (the weights of sample averages) exclude each other; give one"
        )
    if args.log_dir is not None:
        need_package("matplotlib", "--log-dir (its learning_curves.png)", PLOTS_HINT)
    if args.tensorboard is not None:
        need_package("tensorboard", "--tensorboard", "pip install tensorboard")


def make_model(args: argparse.Namespace, vec_env: Any, target: Any = None) -> Any:
    """The model `train` trains; with `vec_env` None only its hyperparameters are checked (nothing is set up).

    A ValueError of the constructor (a bad hyperparameter) is a CliError.
    """
    from sb3_mc import MonteCarloControl, MonteCarloPrediction, OffPolicyMonteCarloControl

    common = {
        "gamma": args.gamma,
        "first_visit": not args.every_visit,
        "alpha": args.alpha,
        "exploring_starts": not args.no_exploring_starts,
        "seed": args.seed,
        "tensorboard_log": args.tensorboard,
        "verbose": args.verbose,
        "_init_setup_model": vec_env is not None,
    }
    try:
        if args.algo == "mc-off-policy":
            extra = {"recency": args.recency, "epsilon": args.epsilon, "behaviour": args.behaviour}
            given = {k: v for k, v in common.items() if k != "alpha"}
            return OffPolicyMonteCarloControl(
                "TabularPolicy", vec_env, **{k: v for k, v in extra.items() if v is not None}, **given
            )
        if args.algo == "mc":
            extra = {"recency": args.recency, "epsilon": args.epsilon, "start_rule": args.start_rule}
            return MonteCarloControl(
                "TabularPolicy",
                vec_env,
                cut_loops=not args.no_cut_loops,
                **{k: v for k, v in extra.items() if v is not None},
                **common,
            )
        policy = target if target is not None else _any_action
        return MonteCarloPrediction(policy, vec_env, recency=args.recency or 0, **common)
    except ValueError as error:
        about = f"--policy {args.policy or 'optimal'}: " if target is not None else ""  # the rest was checked before
        raise CliError(about + error_text(error)) from None


def _any_action(_observation: Any) -> int:
    """The policy a prediction model is checked with before its real target is known."""
    return 0


def training_logger(log_dir: Path, tensorboard: Path | None, verbose: int, name: str) -> Any:
    """SB3's logger for `--log-dir`: progress.csv there, the console with --verbose, and TensorBoard with
    --tensorboard (in `<name>_<n>` as SB3 names its runs; SB3 drops tensorboard_log once a logger is set)."""
    from stable_baselines3.common.logger import Logger, make_output_format
    from stable_baselines3.common.utils import get_latest_run_id

    formats = [make_output_format("csv", str(log_dir))]
    if verbose:
        formats.append(make_output_format("stdout", str(log_dir)))
    if tensorboard is not None:
        run = tensorboard / f"{name}_{get_latest_run_id(str(tensorboard), name) + 1}"
        formats.append(make_output_format("tensorboard", str(run)))
    return Logger(folder=str(log_dir), output_formats=formats)
