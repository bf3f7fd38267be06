"""Racing against uniform exploring starts on the 30x30 open grid, at equal env steps or equal seconds.

`GridWorldVecEnv(256, exploring_starts=True)` on the open 30x30 layout of `bench_scale.py` (gamma 0.999,
MonteCarloControl defaults otherwise). Learns in `--checks` equal chunks of `--steps` env steps and prints,
after each, the seconds so far and how many free cells have a greedy action within 1e-2, 5e-3 and 1e-3 of the
optimal one (value iteration's Q), and of the cells more than 1e-2 off, how many are so by the exact values of
the greedy policy itself (the others are right for the policy as it is: the cells after them are what is off).
With `--seconds S` it learns in chunks of 2M steps until S seconds instead. The chunks are part of the run:
each `learn` call learns from the episodes finished when it returns, so other `--checks` put the updates
elsewhere and give other figures (at 128M steps a seed's cell counts move by a few).

`--refresh-returns None 1000` runs each rule and seed with each of MonteCarloControl's `refresh_returns`
(None: off; N: the pairs leading into a state whose greedy action has just risen by more than `--refresh-gain`
keep at most N fresh returns' weight), one after the other in this process.

Run: python bench/bench_racing_30x30.py [--rules uniform racing] [--seeds 0] [--steps 128e6 | --seconds 60]
         [--recency-horizon auto | None | EPISODES] [--refresh-returns None 1000] [--refresh-gain 0.003]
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
from refresh_option import add_refresh_argument  # noqa: E402

from envs import GridWorldEnv, GridWorldVecEnv  # noqa: E402
from sb3_mc import MonteCarloControl  # noqa: E402
from sb3_mc.dp import TabularModel, policy_evaluation, tabular_model, value_iteration  # noqa: E402
from sb3_mc.dp.model import _backup  # noqa: E402

TOLERANCES = (1e-2, 5e-3, 1e-3)


def line(
    rule: str, seed: int, model: MonteCarloControl, seconds: float, world: TabularModel, q: np.ndarray, free: np.ndarray
) -> str:
    """One printed check: steps, seconds, the free cells whose greedy action is within each tolerance, and how
    many of those more than 1e-2 off are so for the greedy policy's own values too (Q of the policy, exact)."""
    greedy = np.asarray(model.greedy_policy)
    loss = q[free].max(axis=1) - q[free, greedy[free]]
    within = "  ".join(f"{int((loss <= tol).sum())}/{free.size} within {tol:g}" for tol in TOLERANCES)
    steps = f"{model.num_timesteps / 1e6:6.0f}M steps ({model._episodes_seen / 1e6:.2f}M episodes)"
    own = _backup(world, policy_evaluation(world, greedy, GAMMA), GAMMA)
    own_loss = own[free].max(axis=1) - own[free, greedy[free]]
    off = f"off for their own policy {int(((loss > 1e-2) & (own_loss > 1e-2)).sum())}/{int((loss > 1e-2).sum())}"
    return f"{rule:15} seed {seed}  {steps}  {seconds:5.0f} s  {within}  worst {float(loss.max()):.4f}  {off}"


def run(
    rule: str,
    seed: int,
    steps: float | None,
    seconds: float | None,
    checks: int,
    world: TabularModel,
    q: np.ndarray,
    horizon: float | str | None = "auto",
    refresh_returns: int | None = None,
    refresh_gain: float = 0.003,
) -> None:
    layout = open_grid(30)
    env = GridWorldVecEnv(256, seed=seed, exploring_starts=True, **layout)
    free = env.placeable_starts()
    label = rule if refresh_returns is None else f"{rule}+refresh{refresh_returns}"
    model = MonteCarloControl(
        "TabularPolicy",
        env,
        gamma=GAMMA,
        seed=seed,
        start_rule=rule,
        recency_horizon=horizon,
        refresh_returns=refresh_returns,
        refresh_gain=refresh_gain,
    )
    began = time.perf_counter()
    if seconds is None:
        assert steps is not None
        for _ in range(checks):
            model.learn(int(steps) // checks, reset_num_timesteps=False)
            print(line(label, seed, model, time.perf_counter() - began, world, q, free), flush=True)
        return
    while time.perf_counter() - began < seconds:
        model.learn(2_000_000, reset_num_timesteps=False)
    print(line(label, seed, model, time.perf_counter() - began, world, q, free), flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rules", nargs="+", default=["uniform", "racing"], choices=["uniform", "racing"])
    parser.add_argument("--seeds", nargs="+", type=int, default=[0])
    parser.add_argument("--steps", type=float, default=128e6)
    parser.add_argument("--seconds", type=float, default=None)
    parser.add_argument("--checks", type=int, default=4)
    parser.add_argument("--recency-horizon", default="auto", help='"auto", "None" or a number of episodes')
    add_refresh_argument(parser)
    parser.add_argument("--refresh-gain", type=float, default=0.003, help="refresh_gain")
    args = parser.parse_args()
    world = tabular_model(GridWorldEnv(**open_grid(30)))
    horizon = {"auto": "auto", "None": None}.get(args.recency_horizon)
    if horizon is None and args.recency_horizon != "None":
        horizon = float(args.recency_horizon)
    q = np.asarray(value_iteration(world, gamma=GAMMA).Q)
    for seed in args.seeds:
        for rule in args.rules:
            for refresh in args.refresh_returns:
                run(rule, seed, args.steps, args.seconds, args.checks, world, q, horizon, refresh, args.refresh_gain)


if __name__ == "__main__":
    main()
