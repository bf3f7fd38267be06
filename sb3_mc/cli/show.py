"""`sb3-mc show`: print a saved model's policy and values beside the exact ones, and draw them with --png."""

from __future__ import annotations

import argparse

from sb3_mc.cli.env_factory import make_eval_env
from sb3_mc.cli.exact import optimum
from sb3_mc.cli.model_view import describe, save_png
from sb3_mc.cli.models import load_model
from sb3_mc.cli.shared import PLOTS_HINT, RECORDED_KWARGS, need_package, output_file

__all__ = ["cmd_show"]


def cmd_show(args: argparse.Namespace) -> int:
    """Print the model at `args.path` (and save a picture of it with --png); every input is checked first."""
    png = output_file(args.png, "--png") if args.png is not None else None
    if png is not None:
        need_package("matplotlib", "--png", PLOTS_HINT)
    model, env_id, env_kwargs = load_model(args.path, args.gym_packages)
    env = make_eval_env(env_id, env_kwargs, origin=RECORDED_KWARGS)
    solution = optimum(env, float(model.gamma))
    print(f"{type(model).__name__} on {env_id}: {model.num_timesteps:,} steps, gamma={model.gamma:g}\n")
    print(describe(model, env, solution))
    if png is not None:
        path = save_png(model, env, solution, str(png), title=env_id)
        print(f"\npicture saved to {path}")
    return 0
