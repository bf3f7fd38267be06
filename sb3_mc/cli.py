"""The `sb3-mc` command line: train, show and evaluate Monte Carlo models (also `python -m sb3_mc`)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from sb3_mc.cli_common import (
    CliError,
    add_env_arguments,
    add_gym_packages_argument,
    check_env_id,
    import_packages,
    merge_packages,
    parse_env_kwargs,
    run_command,
)
from sb3_mc.common.exploring_starts import is_grid_world_id
from sb3_mc.compare.cli import add_parser as add_compare_parser
from sb3_mc.coverage import VisitRecorder, decision_states, unvisited_line

__all__ = ["CliError", "build_parser", "describe", "load_model", "main"]

ALGOS = ("mc", "mc-prediction")
RECORDED_PACKAGES = "; added to the ones `train` recorded on the model"


# ------------------------------------------------------------------------------------------ envs
def make_train_env(env_id: str, env_kwargs: dict[str, Any], n_envs: int, seed: int | None, exploring: bool):
    """A VecEnv for training: the native GridWorldVecEnv for grid worlds, else a DummyVecEnv."""
    from stable_baselines3.common.env_util import make_vec_env

    from sb3_mc.common.exploring_starts import make_env
    from sb3_mc.common.tabular_spaces import check_tabular_spaces

    try:
        if is_grid_world_id(env_id):
            from envs import GridWorldVecEnv

            kwargs = dict(env_kwargs)
            if exploring:
                kwargs.setdefault("exploring_starts", True)
            vec_env = GridWorldVecEnv(n_envs, seed=seed, **kwargs)
        else:

            def make() -> gym.Env:
                return make_env(env_id, exploring_starts=exploring, **env_kwargs)

            probe = make()
            check_tabular_spaces(probe.observation_space, probe.action_space)
            probe.close()
            vec_env = make_vec_env(make, n_envs=n_envs, seed=seed)
    except (TypeError, ValueError) as error:
        raise CliError(f"cannot train on {env_id}: {error}") from None
    return vec_env


def make_eval_env(env_id: str, env_kwargs: dict[str, Any]) -> gym.Env:
    """The plain env, with a time limit if it has none (so that evaluating a policy that loops ends)."""
    from sb3_mc.common.time_limits import with_time_limit

    try:
        return with_time_limit(gym.make(env_id, **env_kwargs))
    except (TypeError, ValueError) as error:
        raise CliError(f"cannot make {env_id} with {env_kwargs}: {error}") from None


# ---------------------------------------------------------------------------------------- models
def load_model(path: str, gym_packages: list[str] | None = None) -> tuple[Any, str, dict[str, Any]]:
    """Load a saved MonteCarloControl or MonteCarloPrediction, with the env it was trained on.

    `gym_packages` are imported first, then the ones `train` recorded on the model, so that its env id is known.
    """
    from sb3_mc import MonteCarloControl, MonteCarloPrediction

    import_packages(gym_packages)
    file = Path(path)
    if not file.exists() and file.suffix != ".zip":
        file = file.with_suffix(".zip")
    if not file.exists():
        raise CliError(f"no such file: {path}")
    errors = []
    for cls in (MonteCarloControl, MonteCarloPrediction):
        try:
            model = cls.load(file)
        except ValueError as error:
            errors.append(str(error))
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
    raise CliError(f"{path} is not a saved sb3-mc model ({errors[-1] if errors else 'unreadable'})")


def prediction_target(spec: str, env_id: str, env_kwargs: dict[str, Any], gamma: float, gym_packages: list[str]):
    """The policy that `--algo mc-prediction` evaluates: optimal (by DP), random, or a saved control model."""
    if spec == "random":
        rng = np.random.default_rng()
        n_actions = int(make_eval_env(env_id, env_kwargs).action_space.n)
        return lambda _obs: int(rng.integers(n_actions))
    if spec == "optimal":
        from sb3_mc.dp import value_iteration

        try:
            return value_iteration(make_eval_env(env_id, env_kwargs), gamma=gamma).policy
        except (ValueError, RuntimeError) as error:
            raise CliError(f"--policy optimal needs a model of the env: {error}") from None
    model, _, _ = load_model(spec, gym_packages)
    if not hasattr(model, "greedy_policy"):
        raise CliError(f"--policy {spec}: a MonteCarloControl model is needed, got {type(model).__name__}")
    return model.greedy_policy.copy() + int(model.action_space.start)


# --------------------------------------------------------------------------------------- commands
def cmd_train(args: argparse.Namespace) -> int:
    from sb3_mc import MonteCarloControl, MonteCarloPrediction

    gym_packages = merge_packages(args.gym_packages)
    import_packages(gym_packages)
    check_env_id(args.env)
    env_kwargs = parse_env_kwargs(args.env_kwargs)
    exploring = not args.no_exploring_starts
    vec_env = make_train_env(args.env, env_kwargs, args.n_envs, args.seed, exploring)
    common = {
        "gamma": args.gamma,
        "first_visit": not args.every_visit,
        "alpha": args.alpha,
        "seed": args.seed,
        "tensorboard_log": args.tensorboard,
        "verbose": args.verbose,
    }
    try:
        if args.algo == "mc":
            model = MonteCarloControl(
                "TabularPolicy",
                vec_env,
                exploring_starts=exploring,
                **({} if args.recency is None else {"recency": args.recency}),
                epsilon=args.epsilon,
                **common,
            )
        else:
            target = prediction_target(args.policy, args.env, env_kwargs, args.gamma, gym_packages)
            model = MonteCarloPrediction(
                target, vec_env, exploring_starts=exploring, recency=args.recency or 0, **common
            )
    except ValueError as error:
        raise CliError(str(error)) from None
    model.env_id, model.env_kwargs, model.gym_packages = args.env, env_kwargs, gym_packages
    if args.log_dir:
        from stable_baselines3.common.logger import configure

        model.set_logger(configure(args.log_dir, ["csv", "stdout"] if args.verbose else ["csv"]))
    print(f"training {type(model).__name__} on {args.env} ({args.n_envs} envs) for {args.timesteps:,} steps")
    model.learn(args.timesteps, progress_bar=not args.no_progress, log_interval=args.log_interval)
    print(f"{model.num_timesteps:,} steps, {model._episode_num:,} episodes\n")
    env = make_eval_env(args.env, env_kwargs)
    print(describe(model, env, optimum(env, float(model.gamma))))
    if args.save:
        model.save(args.save)
        print(f"\nsaved to {Path(args.save).with_suffix('.zip') if not args.save.endswith('.zip') else args.save}")
    if args.log_dir:
        model.dump_logs()
        from sb3_mc import plots

        curves = plots.save_learning_curves(
            Path(args.log_dir) / "progress.csv", Path(args.log_dir) / "learning_curves.png"
        )
        print(f"training log in {Path(args.log_dir) / 'progress.csv'}, learning curves in {curves}")
    return 0


def learned_policy_and_values(model: Any) -> tuple[np.ndarray | None, np.ndarray]:
    """A control model's greedy policy and the Q of it, NaN where never visited; a prediction model's V."""
    if not hasattr(model, "greedy_policy"):
        return None, model.values
    policy = model.greedy_policy
    values = model.q_table[np.arange(model.n_states), policy].astype(float)
    values[~model.visited] = np.nan
    return policy, values


def optimum(env: gym.Env, gamma: float):
    """The dynamic-programming solution, or None for an env without a model."""
    from sb3_mc.dp import value_iteration

    try:
        return value_iteration(env, gamma=gamma)
    except (ValueError, RuntimeError):
        return None


def _is_blackjack(indexer: Any) -> bool:
    return indexer.kind == "tuple" and tuple(indexer.sizes) == (32, 11, 2)


def describe(model: Any, env: gym.Env, solution: Any) -> str:
    """The model's policy and values as text, beside the dynamic-programming `solution` where there is one.

    States training never visited are marked (`?` actions, `.` or `-` values), and a line counts them.
    """
    from sb3_mc import text

    layout = text.grid_layout(env)
    states = decision_states(env, model.n_states)
    if layout is not None:
        body, notes = _describe_grid(model, layout, solution)
    else:
        body, notes = _describe_table(model, env, states, solution)
    unvisited = unvisited_line(model, states, grid=layout is not None)
    if unvisited:
        notes.append(unvisited)
    return f"{body}\n\n" + "\n".join(notes) if notes else body


def _describe_grid(model: Any, layout: Any, solution: Any) -> tuple[str, list[str]]:
    """Policy arrows and utilities of a grid world, learned beside optimal; and how many actions are optimal."""
    from sb3_mc import text

    gamma = float(model.gamma)
    policy, values = learned_policy_and_values(model)
    lines = []
    if policy is not None:
        right = text.policy_picture(layout, solution.policy) if solution is not None else ""
        lines.append(
            text.side_by_side(
                text.policy_picture(layout, policy, ~model.visited),
                right,
                titles=("learned policy", "optimal policy (dynamic programming)" if right else ""),
            )
        )
        lines.append("")
    right = text.value_picture(layout, text.utilities(layout, solution.V, gamma)) if solution is not None else ""
    lines.append(
        text.side_by_side(
            text.value_picture(layout, text.utilities(layout, values, gamma)),
            right,
            titles=("learned utilities U = R + gamma V", "optimal utilities" if right else ""),
        )
    )
    notes = []
    if policy is not None and solution is not None:
        free = layout.start_states
        matches = int(np.sum(policy[free] == solution.policy[free]))
        notes.append(f"{matches} of {free.size} free cells take the optimal action.")
    return "\n".join(lines), notes


def _describe_table(model: Any, env: gym.Env, states: np.ndarray, solution: Any) -> tuple[str, list[str]]:
    """Blackjack's stick/hit chart (control models) and a table of the states where the policy acts."""
    from sb3_mc import text

    policy, values = learned_policy_and_values(model)
    unknown = ~model.visited
    lines = []
    if _is_blackjack(model.indexer) and policy is not None:
        lines.append(text.blackjack_policy_text(policy, unknown))
        lines.append("")
    lines.append(
        text.state_table(
            model.indexer, values, policy, counts=_state_counts(model), max_rows=40, states=states, unknown=unknown
        )
    )
    notes = []
    if policy is not None and _is_blackjack(model.indexer):
        notes.extend(_blackjack_notes(policy, env))
    elif solution is not None and policy is not None:
        notes.extend(_optimality_notes(policy, env, states, solution, float(model.gamma)))
    return "\n".join(lines), notes


def _optimality_notes(policy: np.ndarray, env: gym.Env, states: np.ndarray, solution: Any, gamma: float) -> list[str]:
    """The policy's exact value from the env's own start beside the optimum, and the share of optimal actions."""
    from sb3_mc.compare.runs import TIE_TOL, start_distribution
    from sb3_mc.dp import policy_evaluation

    start = start_distribution(env, len(policy))
    support = start > 0
    value = float(start[support] @ policy_evaluation(env, policy, gamma=gamma)[support])
    best = float(start[support] @ solution.V[support])
    q = solution.Q[states]
    share = float(np.mean(q[np.arange(states.size), policy[states]] >= q.max(axis=1) - TIE_TOL))
    return [
        f"value of this policy from the env's start: {value:.4f} (optimal: {best:.4f}, dynamic programming)",
        f"the greedy action is optimal in {share:.0%} of the {states.size} states the agent can be in",
    ]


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
    model, env_id, env_kwargs = load_model(args.path, args.gym_packages)
    env = make_eval_env(env_id, env_kwargs)
    solution = optimum(env, float(model.gamma))
    print(f"{type(model).__name__} on {env_id}: {model.num_timesteps:,} steps, gamma={model.gamma:g}\n")
    print(describe(model, env, solution))
    if args.png:
        path = save_png(model, env, solution, args.png, title=env_id)
        print(f"\npicture saved to {path}")
    return 0


def save_png(model: Any, env: gym.Env, solution: Any, png: str, title: str) -> str:
    """The model as a picture: grid heatmaps (beside the optimum), Blackjack's policy panels, or V per state."""
    from sb3_mc import plots, text

    layout = text.grid_layout(env)
    policy, values = learned_policy_and_values(model)
    if layout is not None:
        if solution is not None:
            return str(
                plots.save_grid_comparison(
                    layout,
                    values,
                    policy,
                    solution.V,
                    solution.policy,
                    png,
                    title=f"{type(model).__name__} on {title}",
                )
            )
        return str(plots.save_grid_heatmap(layout, values, policy, png, title=title))
    if _is_blackjack(model.indexer) and policy is not None:
        return str(plots.save_blackjack_policy(policy, png, values=values, title=title))
    return str(plots.save_value_table_plot(values, png, title=title))


def cmd_evaluate(args: argparse.Namespace) -> int:
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.monitor import Monitor

    model, env_id, env_kwargs = load_model(args.path, args.gym_packages)
    env = Monitor(make_eval_env(env_id, env_kwargs))
    env.reset(seed=args.seed)
    if hasattr(model, "target_policy") and model.target_policy is None and getattr(model, "_table", None) is None:
        raise CliError(f"{args.path} evaluated a callable policy that was not saved; nothing to evaluate")
    recorder = VisitRecorder(model)
    # warn=False: only SB3's "Evaluation environment is not wrapped with a ``Monitor`` wrapper" (it is wrapped);
    # the model's own warning about unvisited states stays visible.
    mean, std = evaluate_policy(
        recorder, env, n_eval_episodes=args.episodes, deterministic=not args.stochastic, warn=False
    )
    print(f"{env_id}: mean return {mean:.4f} +/- {std:.4f} over {args.episodes} episodes")
    unvisited = recorder.unvisited_line()
    if unvisited:
        print(unvisited)
    return 0


# ----------------------------------------------------------------------------------------- parser
def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text}")
    return value


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="sb3-mc", description="Monte Carlo methods for Stable-Baselines3.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    train = sub.add_parser("train", help="train a model and save it")
    add_env_arguments(train, "env id (Gymnasium's, GridWorld4x3-v0 / GridWorld-v0, or one --gym-packages registers)")
    train.add_argument("--algo", choices=ALGOS, default="mc", help="mc: control; mc-prediction: V of a policy")
    train.add_argument("--timesteps", type=_positive_int, default=200_000)
    train.add_argument("--n-envs", type=_positive_int, default=1)
    train.add_argument("--seed", type=int, default=None)
    train.add_argument("--gamma", type=float, default=1.0)
    train.add_argument("--alpha", type=float, default=None, help="constant step size (default: sample averages)")
    train.add_argument("--recency", type=int, default=None, help="recency weight of the averages (mc: 1)")
    train.add_argument("--epsilon", type=float, default=0.0, help="epsilon-soft exploration (mc)")
    train.add_argument("--every-visit", action="store_true", help="every-visit instead of first-visit returns")
    train.add_argument("--no-exploring-starts", action="store_true", help="start where the env starts")
    train.add_argument(
        "--policy", default="optimal", help="mc-prediction: 'optimal' (by DP), 'random', or a saved mc model"
    )
    train.add_argument("--env-kwargs", default=None, help="JSON object of env kwargs")
    train.add_argument("--save", default=None, help="where to save the model (.zip)")
    train.add_argument("--tensorboard", default=None, help="tensorboard log folder")
    train.add_argument("--log-dir", default=None, help="write progress.csv and learning_curves.png there")
    train.add_argument("--log-interval", type=_positive_int, default=1000, help="episodes between log rows")
    train.add_argument("--no-progress", action="store_true", help="no progress bar")
    train.add_argument("--verbose", type=int, default=0)
    train.set_defaults(func=cmd_train)

    show = sub.add_parser("show", help="print a saved model's policy and values")
    show.add_argument("path")
    show.add_argument("--png", default=None, help="also save a picture there")
    add_gym_packages_argument(show, RECORDED_PACKAGES)
    show.set_defaults(func=cmd_show)

    evaluate = sub.add_parser("evaluate", help="mean and std of the return of a saved model")
    evaluate.add_argument("path")
    evaluate.add_argument("--episodes", type=_positive_int, default=100)
    evaluate.add_argument("--seed", type=int, default=0)
    evaluate.add_argument("--stochastic", action="store_true", help="sample the epsilon-soft policy")
    add_gym_packages_argument(evaluate, RECORDED_PACKAGES)
    evaluate.set_defaults(func=cmd_evaluate)

    add_compare_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """`sb3-mc`: parse the command line and run the command; bad input is one line on stderr and exit code 2."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help(sys.stderr)
        return 2
    return run_command(args)
