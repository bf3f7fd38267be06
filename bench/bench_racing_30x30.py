"""Racing against uniform exploring starts on the 30x30 open grid, at equal env steps or equal seconds.

`GridWorldVecEnv(256, exploring_starts=True)` on the open 30x30 layout of `bench_scale.py` (gamma 0.999,
MonteCarloControl defaults otherwise). Learns in `--checks` equal chunks of `--steps` env steps and prints,
after each, the seconds so far and how many free cells have a greedy action within 1e-2, 5e-3 and 1e-3 of the
optimal one (value iteration's Q). With `--seconds S` it learns in chunks of 2M steps until S seconds instead.

Run: python bench/bench_racing_30x30.py [--rules uniform racing] [--seeds 0] [--steps 128e6 | --seconds 60]
         [--recency-horizon auto | None | EPISODES]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench_scale import GAMMA, open_grid  # noqa: E402

from envs import GridWorldEnv, GridWorldVecEnv  # noqa: E402
from sb3_mc import MonteCarloControl  # noqa: E402
from sb3_mc.dp import value_iteration  # noqa: E402

TOLERANCES = (1e-2, 5e-3, 1e-3)


def line(rule: str, seed: int, model: MonteCarloControl, seconds: float, q: np.ndarray, free: np.ndarray) -> str:
    """One printed check: steps, seconds, and the free cells whose greedy action is within each tolerance."""
    greedy = np.asarray(model.greedy_policy)
    loss = q[free].max(axis=1) - q[free, greedy[free]]
    within = "  ".join(f"{int((loss <= tol).sum())}/{free.size} within {tol:g}" for tol in TOLERANCES)
    steps = f"{model.num_timesteps / 1e6:6.0f}M steps ({model._episodes_seen / 1e6:.2f}M episodes)"
    return f"{rule:8} seed {seed}  {steps}  {seconds:5.0f} s  {within}  worst {float(loss.max()):.4f}"


def run(
    rule: str,
    seed: int,
    steps: float | None,
    seconds: float | None,
    checks: int,
    q: np.ndarray,
    horizon: float | str | None = "auto",
) -> None:
    layout = open_grid(30)
    env = GridWorldVecEnv(256, seed=seed, exploring_starts=True, **layout)
    free = env.placeable_starts()
    model = MonteCarloControl("TabularPolicy", env, gamma=GAMMA, seed=seed, start_rule=rule, recency_horizon=horizon)
    began = time.perf_counter()
    if seconds is None:
        assert steps is not None
        for _ in range(checks):
            model.learn(int(steps) // checks, reset_num_timesteps=False)
            print(line(rule, seed, model, time.perf_counter() - began, q, free), flush=True)
        return
    while time.perf_counter() - began < seconds:
        model.learn(2_000_000, reset_num_timesteps=False)
    print(line(rule, seed, model, time.perf_counter() - began, q, free), flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rules", nargs="+", default=["uniform", "racing"], choices=["uniform", "racing"])
    parser.add_argument("--seeds", nargs="+", type=int, default=[0])
    parser.add_argument("--steps", type=float, default=128e6)
    parser.add_argument("--seconds", type=float, default=None)
    parser.add_argument("--checks", type=int, default=4)
    parser.add_argument("--recency-horizon", default="auto", help='"auto", "None" or a number of episodes')
    args = parser.parse_args()
    horizon = {"auto": "auto", "None": None}.get(args.recency_horizon)
    if horizon is None and args.recency_horizon != "None":
        horizon = float(args.recency_horizon)
    q = np.asarray(value_iteration(GridWorldEnv(**open_grid(30)), gamma=GAMMA).Q)
    for seed in args.seeds:
        for rule in args.rules:
            run(rule, seed, args.steps, args.seconds, args.checks, q, horizon)


if __name__ == "__main__":
    main()
