"""`sb3-mc evaluate`: the mean and std of a saved model's return on the env it was trained on, with what cut
or unvisited states mean for them."""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np

from sb3_mc.cli.env_factory import make_eval_env
from sb3_mc.cli.models import load_model
from sb3_mc.cli.shared import RECORDED_KWARGS, CliError
from sb3_mc.cli.unvisited_states import VisitRecorder

__all__ = ["cmd_evaluate"]


def _plays_at_random(model: Any) -> bool:
    """Whether `model` is a prediction model whose evaluated policy is a table of action probabilities that are
    not all 0 or 1 (the equiprobable policy of `--policy random`, say)."""
    target = getattr(model, "target_policy", None) if not hasattr(model, "greedy_policy") else None
    if not isinstance(target, (np.ndarray, list, tuple)) or np.ndim(target) != 2:
        return False
    probs = np.asarray(target, dtype=np.float64)
    return bool(((probs > 0) & (probs < 1)).any())


def cmd_evaluate(args: argparse.Namespace) -> int:
    """Play the model at `args.path` for `args.episodes` episodes and print the mean return and its notes."""
    model, env_id, env_kwargs = load_model(args.path, args.gym_packages)
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.monitor import Monitor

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
