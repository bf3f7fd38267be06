"""The `sb3-mc` command line: train, show and evaluate Monte Carlo models (also `python -m sb3_mc`)."""

from __future__ import annotations

import argparse
import contextlib
import importlib.util
import io
import os
import pickle
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from sb3_mc.cli_common import (
    ArgumentParser,
    CliError,
    add_env_arguments,
    add_gym_packages_argument,
    check_env_id,
    check_python_env_count,
    error_text,
    import_packages,
    integer,
    kwargs_text,
    merge_packages,
    number,
    output_dir,
    output_file,
    parse_env_kwargs,
    positive_int,
    run_command,
    seed,
    show_warnings_as_lines,
)
from sb3_mc.common.exploring_starts import is_grid_world_id
from sb3_mc.compare.cli import add_parser as add_compare_parser
from sb3_mc.coverage import VisitRecorder, decision_states, unvisited_line

__all__ = ["CliError", "build_parser", "describe", "load_model", "main"]

ALGOS = ("mc", "mc-off-policy", "mc-prediction")
RECORDED_PACKAGES = "; added to the ones `train` recorded on the model"
RECORDED_KWARGS = "the env kwargs recorded on the model"
LOG_FILES = ("progress.csv", "learning_curves.png")
PLOTS_HINT = "pip install 'sb3-mc[plots]'"
EXACT_TARGET_TITLE = "evaluated policy, exact (dynamic programming)"
TEXT_WIDTH = 200  # the widest picture `show` and `train` print; a larger grid's is left to --png


# ------------------------------------------------------------------------------------------ envs
def make_train_env(env_id: str, env_kwargs: dict[str, Any], n_envs: int, seed: int | None, exploring: bool):
    """A VecEnv for training: the native GridWorldVecEnv for grid worlds and BlackjackVecEnv for Blackjack-v1 (with
    its kwargs `sab`, `natural` or none), else a DummyVecEnv.

    Any error of the env's constructor is a CliError naming the env and its kwargs; a non-tabular env, or more
    Python envs than fit (in number or in memory), is one too, found before the DummyVecEnv is built.
    """
    from stable_baselines3.common.env_util import make_vec_env

    from sb3_mc.common.exploring_starts import make_env
    from sb3_mc.common.tabular_spaces import check_tabular_spaces

    if is_grid_world_id(env_id):
        from envs import GridWorldVecEnv

        kwargs = {"exploring_starts": True, **env_kwargs} if exploring else dict(env_kwargs)
        return built(lambda: GridWorldVecEnv(n_envs, seed=seed, **kwargs), env_id, env_kwargs, n_envs=n_envs)
    if env_id == "Blackjack-v1" and set(env_kwargs) <= {"sab", "natural"}:
        from envs import BlackjackVecEnv

        rules = {**gym.spec(env_id).kwargs, **env_kwargs}  # the id's registered rules unless told
        return built(
            lambda: BlackjackVecEnv(n_envs, seed=seed, exploring_starts=exploring, **rules),
            env_id,
            env_kwargs,
            n_envs=n_envs,
        )

    def make() -> gym.Env:
        return make_env(env_id, exploring_starts=exploring, **env_kwargs)

    probe = built(make, env_id, env_kwargs)
    try:
        check_tabular_spaces(probe.observation_space, probe.action_space)
    except ValueError as error:
        raise CliError(f"cannot train on {env_id}: {error}") from None
    finally:
        probe.close()
    check_python_env_count(n_envs, lambda k: built(lambda: make_vec_env(make, n_envs=k), env_id, env_kwargs), env_id)
    return built(lambda: make_vec_env(make, n_envs=n_envs, seed=seed), env_id, env_kwargs, n_envs=n_envs)


def make_eval_env(env_id: str, env_kwargs: dict[str, Any], origin: str = "--env-kwargs") -> gym.Env:
    """The plain env, with a time limit if it has none (so that evaluating a policy that loops ends)."""
    from sb3_mc.common.time_limits import with_time_limit

    return built(lambda: with_time_limit(gym.make(env_id, **env_kwargs)), env_id, env_kwargs, origin=origin)


def built(
    build: Callable[[], Any],
    env_id: str,
    env_kwargs: dict[str, Any],
    n_envs: int | None = None,
    origin: str = "--env-kwargs",
) -> Any:
    """`build()`, with any exception it raises as a one-line CliError naming the env, its kwargs and `origin`."""
    what = f"{n_envs:,} copies of {env_id}" if n_envs and n_envs > 1 else env_id
    given = f" with {origin} {kwargs_text(env_kwargs)}" if env_kwargs else ""
    try:
        return build()
    except MemoryError:
        raise CliError(f"cannot make {what}{given}: not enough memory; use fewer envs (--n-envs)") from None
    except Exception as error:
        raise CliError(f"cannot make {what}{given}: {error_text(error)}") from None


# ---------------------------------------------------------------------------------------- models
def load_model(path: str, gym_packages: list[str] | None = None) -> tuple[Any, str, dict[str, Any]]:
    """Load a saved MonteCarloControl or MonteCarloPrediction, with the env it was trained on.

    `gym_packages` are imported first, then the ones `train` recorded on the model, so that its env id is known.
    Anything that is not such a model (a folder, a damaged file, another algorithm's) is a one-line CliError.
    """
    from sb3_mc import MonteCarloControl, MonteCarloPrediction, OffPolicyMonteCarloControl

    import_packages(gym_packages)
    file = model_file(path)
    errors: list[Exception] = []
    for cls in (MonteCarloControl, OffPolicyMonteCarloControl, MonteCarloPrediction):
        try:
            model = cls.load(file)
        except Exception as error:  # torch, zipfile and json raise many kinds for a file that is not a model
            errors.append(error)
            continue
        env_id = getattr(model, "env_id", None)
        env_kwargs = getattr(model, "env_kwargs", {}) or {}
        if env_id is None:
            raise CliError(f"{path} was not saved by `sb3-mc train` (it does not record its env id)")
        import_packages(getattr(model, "gym_packages", None), origin=f"recorded in {file} by sb3-mc train")
        try:
            check_env_id(env_id)
        except CliError as error:
            raise CliError(f"{file} was trained on an env this process does not know: {error}") from None
        return model, env_id, env_kwargs
    raise CliError(f"{path} is not a saved sb3-mc model ({_load_error(errors[0])})")


def model_file(path: str) -> Path:
    """The file `load` reads for `path` (as SB3: the path, else the path with ".zip"); a CliError if there is none."""
    file = Path(path)
    if not file.exists() and Path(f"{path}.zip").exists():
        file = Path(f"{path}.zip")
    if file.is_dir():
        raise CliError(f"{path} is a folder, not a saved model (the .zip file `sb3-mc train --save` writes)")
    if not file.exists():
        raise CliError(f"no such file: {path}" + ("" if path.endswith(".zip") else f" (nor {path}.zip)"))
    if not os.access(file, os.R_OK):
        raise CliError(f"{path} cannot be read (permission denied)")
    return file


def _load_error(error: Exception) -> str:
    if isinstance(error, pickle.UnpicklingError):  # torch's advice (weights_only=False) would run the file's code
        return "torch cannot read the tensors saved in it (UnpicklingError): it is damaged or was not written by sb3-mc"
    return error_text(error)


def prediction_target(spec: str, env: gym.Env, gamma: float, gym_packages: list[str]):
    """The policy that `--algo mc-prediction` evaluates: optimal (by DP), random, or a saved control model.

    "random" is the equiprobable policy as a table of action probabilities, so that the model keeps it when saved
    (`show` compares with its exact values, `evaluate` plays it); the model's seed draws its actions."""
    from sb3_mc.common.tabular_spaces import StateIndexer

    if spec == "random":
        n_actions = int(env.action_space.n)
        return np.full((StateIndexer(env.observation_space).n_states, n_actions), 1.0 / n_actions)
    if spec == "optimal":
        from sb3_mc.dp import value_iteration

        try:
            optimum = value_iteration(_dp_model(env, StateIndexer(env.observation_space)), gamma=gamma).policy
            return optimum + int(env.action_space.start)  # the evaluated policy holds the env's actions
        except (ValueError, RuntimeError) as error:
            raise CliError(f"--policy optimal needs a model of the env: {error}") from None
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


# --------------------------------------------------------------------------------------- commands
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
    """The episodes of a fresh model's training: those that ended, and those sb3-mc cut because the policy looped."""
    text = f"{model._episode_num:,} episodes"
    cut = model._episodes_seen - model._episode_num
    if cut > 0 and model._episode_cut is not None:
        text += f" (and {cut:,} cut at {model._episode_cut:,} steps: the env has no time limit and the policy looped)"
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
    if args.alpha is not None and args.recency is not None:
        raise CliError(
            "--alpha (a constant step size) and --recency (the weights of sample averages) exclude each other; give one"
        )
    if args.log_dir is not None:
        _need_package("matplotlib", "--log-dir (its learning_curves.png)", PLOTS_HINT)
    if args.tensorboard is not None:
        _need_package("tensorboard", "--tensorboard", "pip install tensorboard")


def _need_package(module: str, option: str, hint: str) -> None:
    if importlib.util.find_spec(module) is None:
        raise CliError(f"{option} needs {module}, which is not installed: {hint}")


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
            extra = {"recency": args.recency, "epsilon": args.epsilon}
            return MonteCarloControl(
                "TabularPolicy", vec_env, **{k: v for k, v in extra.items() if v is not None}, **common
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


def learned_policy_and_values(model: Any) -> tuple[np.ndarray | None, np.ndarray]:
    """A control model's greedy policy and the Q of it, NaN where never visited; a prediction model's V."""
    if not hasattr(model, "greedy_policy"):
        return None, model.values
    policy = model.greedy_policy
    values = model.q_table[np.arange(model.n_states), policy].astype(float)
    values[~model.visited] = np.nan
    return policy, values


def optimum(env: gym.Env, gamma: float):
    """The dynamic-programming solution, or None for an env without a model, or one DP cannot solve (said on
    stderr: the printout then has no optimum beside the learned values, and the user should know why)."""
    from sb3_mc.dp import value_iteration

    try:
        return value_iteration(env, gamma=gamma)
    except ValueError:
        return None
    except RuntimeError as error:
        print(
            f"note: no exact optimum to compare with: {error_text(error)} (at gamma=1 a state from which no terminal "
            "can be reached makes the optimal values unbounded or undefined; --gamma below 1 always has one)",
            file=sys.stderr,
        )
        return None


def _is_blackjack(indexer: Any) -> bool:
    return indexer.kind == "tuple" and tuple(indexer.sizes) == (32, 11, 2)


def _dp_model(env: gym.Env, indexer: Any) -> Any:
    """What dynamic programming solves for `env`: the env itself (its toy-text model), or for Blackjack-v1, which
    has none of its own, sb3_mc.blackjack_model's exact one."""
    if _is_blackjack(indexer):
        from sb3_mc.blackjack_model import blackjack_tabular_model

        return blackjack_tabular_model()
    return env


def describe(model: Any, env: gym.Env, solution: Any) -> str:
    """The model's policy and values as text, beside the dynamic-programming `solution` where there is one.

    States training never visited are marked (`?` actions, `.` or `-` values), and a line counts them.
    """
    from sb3_mc import text

    layout = text.grid_layout(env)
    states = decision_states(env, model.n_states)
    if layout is not None:
        body, notes = _describe_grid(model, env, layout, solution)
    else:
        body, notes = _describe_table(model, env, states, solution)
    unvisited = unvisited_line(model, states, grid=layout is not None)
    if unvisited:
        notes.append(unvisited)
    return f"{body}\n\n" + "\n".join(notes) if notes else body


def _describe_grid(model: Any, env: gym.Env, layout: Any, solution: Any) -> tuple[str, list[str]]:
    """Policy arrows and utilities of a grid world, learned beside optimal; how many actions are optimal (ties
    count: DP's picture shows one of them) and the policy's exact value from the start."""
    from sb3_mc import text
    from sb3_mc.dp import optimal_actions

    gamma = float(model.gamma)
    policy, values = learned_policy_and_values(model)
    lines = []
    if policy is not None:
        right = text.policy_picture(layout, solution.policy) if solution is not None else ""
        picture = text.side_by_side(
            text.policy_picture(layout, policy, ~model.visited),
            right,
            titles=("learned policy", "optimal policy (dynamic programming)" if right else ""),
        )
        lines.extend([_fitting(picture, "the policy"), ""])
    if policy is None:  # a prediction model: beside the exact values of the policy it evaluated, where known
        reference, title = _target_values(model, env), "true utilities of the evaluated policy"
    else:
        reference, title = (solution.V if solution is not None else None), "optimal utilities"
    right = text.value_picture(layout, text.utilities(layout, reference, gamma)) if reference is not None else ""
    picture = text.side_by_side(
        text.value_picture(layout, text.utilities(layout, values, gamma)),
        right,
        titles=("learned utilities U = R + gamma V", title if right else ""),
    )
    lines.append(_fitting(picture, "the utilities"))
    notes = _prediction_notes(model, values, reference) if policy is None else []
    if policy is not None and solution is not None:
        free = layout.start_states
        matches = int(optimal_actions(solution.Q)[free, policy[free]].sum())
        notes.append(f"{matches} of {free.size} free cells take an optimal action.")
        notes.append(_start_value_note(policy, env, solution, gamma))
    return "\n".join(lines), notes


def _target_values(model: Any, env: gym.Env) -> np.ndarray | None:
    """The exact V (dynamic programming) of the policy a prediction model evaluated, if the model holds it (an
    action table or action probabilities, not a callable) and the env has a model (Blackjack: sb3_mc's); else
    None."""
    from sb3_mc.dp import policy_evaluation

    table = getattr(model, "_table", None)
    target = getattr(model, "target_policy", None)
    if table is not None:
        policy = table - int(model.action_space.start)
    elif isinstance(target, (np.ndarray, list, tuple)) and np.ndim(target) == 2:
        policy = np.asarray(target, dtype=np.float64)
    else:
        return None
    try:
        return policy_evaluation(_dp_model(env, model.indexer), policy, gamma=float(model.gamma))
    except (ValueError, RuntimeError):
        return None


def _prediction_notes(model: Any, values: np.ndarray, exact: np.ndarray | None) -> list[str]:
    """How far a prediction model's estimates are from the exact values of its policy, over the visited states."""
    if exact is None:
        return []
    seen = np.flatnonzero(model.visited & np.isfinite(exact))
    if not seen.size:
        return []
    error = np.abs(values[seen] - exact[seen])
    worst = model.indexer.observation(int(seen[np.argmax(error)]))
    return [
        f"error against the exact values of the evaluated policy (dynamic programming), over the {seen.size} "
        f"visited states: mean {error.mean():.4f}, largest {error.max():.4f} (state {worst!r})"
    ]


def _fitting(picture: str, what: str) -> str:
    """`picture`, or a line saying where to see it when its lines are wider than TEXT_WIDTH (a large grid)."""
    width = max((len(line) for line in picture.splitlines()), default=0)
    if width <= TEXT_WIDTH:
        return picture
    return (
        f"({what} of this grid would print {width} characters a line; `sb3-mc show <model> --png <file>` draws it "
        "as a picture)"
    )


def _describe_table(model: Any, env: gym.Env, states: np.ndarray, solution: Any) -> tuple[str, list[str]]:
    """Blackjack's stick/hit chart (control models) and a table of the states where the policy acts."""
    from sb3_mc import text

    policy, values = learned_policy_and_values(model)
    unknown = ~model.visited
    lines = []
    if _is_blackjack(model.indexer) and policy is not None:
        lines.append(text.blackjack_policy_text(policy, unknown))
        lines.append("")
    first = int(model.action_space.start)  # shown as the env's actions, not 0-based indices
    names = [str(first + a) for a in range(int(model.action_space.n))] if first else None
    lines.append(
        text.state_table(
            model.indexer,
            values,
            policy,
            action_names=names,
            counts=_state_counts(model),
            max_rows=40,
            states=states,
            unknown=unknown,
        )
    )
    notes = []
    if policy is not None and _is_blackjack(model.indexer):
        notes.extend(_blackjack_notes(policy, env))
    elif solution is not None and policy is not None:
        notes.extend(_optimality_notes(policy, env, states, solution, float(model.gamma)))
    elif policy is None:
        notes.extend(_prediction_notes(model, values, _target_values(model, env)))
    return "\n".join(lines), notes


def _optimality_notes(policy: np.ndarray, env: gym.Env, states: np.ndarray, solution: Any, gamma: float) -> list[str]:
    """The policy's exact value from the env's own start beside the optimum, and the share of optimal actions."""
    from sb3_mc.dp import optimal_actions

    share = float(np.mean(optimal_actions(solution.Q[states])[np.arange(states.size), policy[states]]))
    return [
        _start_value_note(policy, env, solution, gamma),
        f"the greedy action is optimal in {share:.0%} of the {states.size} states the agent can be in",
    ]


def _start_value_note(policy: np.ndarray, env: gym.Env, solution: Any, gamma: float) -> str:
    """The exact value of `policy` from the env's own start (not an exploring one), beside the optimum's."""
    from sb3_mc.compare.runs import start_distribution
    from sb3_mc.dp import policy_evaluation

    start = start_distribution(env, len(policy))
    support = start > 0
    value = float(start[support] @ policy_evaluation(env, policy, gamma=gamma)[support])
    best = float(start[support] @ solution.V[support])
    return f"value of this policy from the env's start: {value:.4f} (optimal: {best:.4f}, dynamic programming)"


def _blackjack_notes(policy: np.ndarray, env: gym.Env) -> list[str]:
    """Blackjack: the policy's exact value on the env's own deal and rules, and its agreement with Figure 5.2."""
    from sb3_mc import blackjack_model as bm

    try:
        rules = bm.rules_of(env)
    except ValueError:
        return []
    value = bm.policy_start_value(policy, rules)
    best = bm.policy_start_value(bm.FIGURE_5_2_POLICY, rules)
    return [
        f"value of this policy on the env's own deal (sab={rules.sab}, natural={rules.natural}): {value:.4f} a hand "
        f"(optimal: {best:.4f}, exact)",
        f"agrees with Sutton & Barto's Figure 5.2 in {bm.figure_5_2_agreement(policy):.1%} of its 200 cells",
    ]


def _state_counts(model: Any) -> np.ndarray:
    counts = model.visit_counts
    return counts.sum(axis=1) if counts.ndim == 2 else counts


def cmd_show(args: argparse.Namespace) -> int:
    png = output_file(args.png, "--png") if args.png is not None else None
    if png is not None:
        _need_package("matplotlib", "--png", PLOTS_HINT)
    model, env_id, env_kwargs = load_model(args.path, args.gym_packages)
    env = make_eval_env(env_id, env_kwargs, origin=RECORDED_KWARGS)
    solution = optimum(env, float(model.gamma))
    print(f"{type(model).__name__} on {env_id}: {model.num_timesteps:,} steps, gamma={model.gamma:g}\n")
    print(describe(model, env, solution))
    if png is not None:
        path = save_png(model, env, solution, str(png), title=env_id)
        print(f"\npicture saved to {path}")
    return 0


def save_png(model: Any, env: gym.Env, solution: Any, png: str, title: str) -> str:
    """The model as a picture: grid heatmaps (beside the optimum), Blackjack's policy panels, or V per state."""
    from sb3_mc import plots, text

    layout = text.grid_layout(env)
    policy, values = learned_policy_and_values(model)
    if layout is not None:
        heading = f"{type(model).__name__} on {title}"
        if policy is not None and solution is not None:
            return str(
                plots.save_grid_comparison(
                    layout, values, policy, solution.V, solution.policy, png, title=heading, optimal_q=solution.Q
                )
            )
        exact = _target_values(model, env) if policy is None else None
        if exact is not None:  # a prediction model, beside the exact values of the policy it evaluated
            return str(
                plots.save_grid_comparison(
                    layout, values, None, exact, None, png, title=heading, reference_title=EXACT_TARGET_TITLE
                )
            )
        return str(plots.save_grid_heatmap(layout, values, policy, png, title=title))
    if _is_blackjack(model.indexer) and policy is not None:
        return str(plots.save_blackjack_policy(policy, png, values=values, title=title))
    return str(plots.save_value_table_plot(values, png, title=title))


def _plays_at_random(model: Any) -> bool:
    """Whether `model` is a prediction model whose evaluated policy is a table of action probabilities that are
    not all 0 or 1 (the equiprobable policy of `--policy random`, say)."""
    target = getattr(model, "target_policy", None) if not hasattr(model, "greedy_policy") else None
    if not isinstance(target, (np.ndarray, list, tuple)) or np.ndim(target) != 2:
        return False
    probs = np.asarray(target, dtype=np.float64)
    return bool(((probs > 0) & (probs < 1)).any())


def cmd_evaluate(args: argparse.Namespace) -> int:
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.monitor import Monitor

    model, env_id, env_kwargs = load_model(args.path, args.gym_packages)
    env = Monitor(make_eval_env(env_id, env_kwargs, origin=RECORDED_KWARGS))
    env.reset(seed=args.seed)
    if hasattr(model, "target_policy") and model.target_policy is None and getattr(model, "_table", None) is None:
        raise CliError(f"{args.path} evaluated a callable policy that was not saved; nothing to evaluate")
    recorder = VisitRecorder(model)
    cut = [0]

    def count_cut(local_vars: dict[str, Any], _globals: dict[str, Any]) -> None:
        if local_vars["done"] and local_vars["info"].get("TimeLimit.truncated", False):
            cut[0] += 1

    # warn=False: only SB3's "Evaluation environment is not wrapped with a ``Monitor`` wrapper" (it is wrapped);
    # the model's own warning about unvisited states stays visible.
    # A prediction model plays the policy it evaluated as it is: one of action probabilities samples them.
    deterministic = not args.stochastic and not _plays_at_random(model)
    mean, std = evaluate_policy(
        recorder, env, n_eval_episodes=args.episodes, deterministic=deterministic, warn=False, callback=count_cut
    )
    print(f"{env_id}: mean return {mean:.4f} +/- {std:.4f} over {args.episodes} episodes")
    gamma = float(getattr(model, "gamma", 1.0))
    if cut[0]:
        limit = getattr(env.spec, "max_episode_steps", None)
        steps = f" of {limit} steps" if limit else ""
        if cut[0] == args.episodes:
            why = "the policy never reaches the end from where the env starts"
        elif gamma == 1.0:
            why = (
                "the mean is of returns cut short, so it can lie below the policy's exact value that `sb3-mc show` "
                "gives (computed without a time limit)"
            )
        else:
            why = "the mean is of returns cut short"
        print(
            f"{cut[0]} of {args.episodes} episodes were cut by the time limit{steps} before they ended (their "
            f"returns are those of the steps until then): {why}"
        )
    if gamma < 1.0:
        print(
            f"(the mean is of undiscounted returns; the values `sb3-mc show` gives are discounted at gamma={gamma:g}, "
            "so the two are not on the same scale)"
        )
    unvisited = recorder.unvisited_line()
    if unvisited:
        print(unvisited)
    return 0


# ----------------------------------------------------------------------------------------- parser
def build_parser() -> argparse.ArgumentParser:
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
        "--policy", default=None, help="mc-prediction: 'optimal' (by DP, the default), 'random', or a saved mc model"
    )
    train.add_argument("--env-kwargs", default=None, help="JSON object of env kwargs")
    train.add_argument("--save", default=None, help="where to save the model (.zip)")
    train.add_argument("--tensorboard", default=None, help="tensorboard log folder")
    train.add_argument("--log-dir", default=None, help="write progress.csv and learning_curves.png there")
    train.add_argument("--log-interval", type=positive_int, default=1000, help="episodes between log rows")
    train.add_argument("--no-progress", action="store_true", help="no progress bar")
    train.add_argument("--verbose", type=integer, default=0)
    train.set_defaults(func=cmd_train)

    show = sub.add_parser("show", help="print a saved model's policy and values")
    show.add_argument("path")
    show.add_argument("--png", default=None, help="also save a picture there")
    add_gym_packages_argument(show, RECORDED_PACKAGES)
    show.set_defaults(func=cmd_show)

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
    evaluate.set_defaults(func=cmd_evaluate)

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
