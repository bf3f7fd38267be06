"""MonteCarloControl as the world grows: share of cells with an optimal greedy action and the start-value gap.

Open N x N grids (`GridWorld-v0` layout: one +1 terminal in the top-right corner, start bottom-left, step reward
-0.04), gamma = 0.999, `GridWorldVecEnv(n_envs, exploring_starts=True)`. A callback checks the greedy policy at
fixed step intervals against the exact optimum (`sb3_mc.dp`): a cell counts as optimal when its greedy action's
optimal value is within 1e-3 of the best (ties and near-ties count), and the greedy policy's exact start value
is compared with the optimal one. Prints one row per check and a summary table; writes the curves as a PNG.

Run: python bench/bench_scale.py --sizes 10 30 --steps 2e7 8e7 [--recency 1 3] [--png docs/scale_curves.png]
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from stable_baselines3.common.callbacks import BaseCallback

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from refresh_option import add_refresh_argument  # noqa: E402

import envs  # noqa: E402
from envs.layout import FREE  # noqa: E402
from sb3_mc import MonteCarloControl  # noqa: E402
from sb3_mc.dp import policy_evaluation, tabular_model, value_iteration  # noqa: E402

GAMMA = 0.999
NEAR_TIE = 1e-3


def open_grid(n: int) -> dict:
    """The layout of an open n x n world (the default 4x3 world for n = 0)."""
    if n == 0:
        return {}
    return {"rows": n, "cols": n, "terminals": {(0, n - 1): 1.0}, "start": (n - 1, 0), "step_reward": -0.04}


class ScaleWatch(BaseCallback):
    """Every `every` steps: the share of free cells with a near-optimal greedy action and the start-value gap."""

    def __init__(self, env: envs.GridWorldEnv, q_star: np.ndarray, every: int) -> None:
        super().__init__()
        self.env, self.q_star, self.every = env, q_star, every
        self.v_star = q_star.max(axis=1)
        self.free = np.flatnonzero(env.layout.kind == FREE)
        self.start = env.layout.start_state
        self.rows: list[tuple[int, float, float, float]] = []
        self.next = every
        self.t0 = time.perf_counter()
        self.paused = 0.0

    def _on_step(self) -> bool:
        if self.num_timesteps >= self.next:
            self.next += self.every
            pause = time.perf_counter()
            self.rows.append((self.num_timesteps, pause - self.t0 - self.paused, *self.judge()))
            self.paused += time.perf_counter() - pause
        return True

    def judge(self) -> tuple[float, float]:
        greedy = self.model.greedy_policy.copy()
        chosen = self.q_star[np.arange(greedy.size), greedy]
        share = float(np.mean(chosen[self.free] >= self.v_star[self.free] - NEAR_TIE))
        value = float(policy_evaluation(self.env, greedy, gamma=GAMMA)[self.start])
        return share, value


def gap_by_cell(env: envs.GridWorldEnv, q_star: np.ndarray, policy: np.ndarray) -> np.ndarray:
    """Each cell's share of the start-value gap of `policy`: its discounted visits from the start times the optimal
    value its greedy action gives up (V*(s0) - V(s0) = sum over s of d(s) (V*(s) - Q*(s, policy(s))), exactly)."""
    n_states = policy.size
    system = sp.identity(n_states, format="csc") - GAMMA * tabular_model(env).policy_matrix(policy).T
    start = np.zeros(n_states)
    start[env.layout.start_state] = 1.0
    visits = spla.spsolve(system.tocsc(), start)
    return visits * (q_star.max(axis=1) - q_star[np.arange(n_states), policy])


def where_the_gap_sits(env: envs.GridWorldEnv, q_star: np.ndarray, policy: np.ndarray) -> str:
    """How many cells carry half and 80% of the start-value gap, and how far from the start the half lies."""
    loss = gap_by_cell(env, q_star, policy)
    total = float(loss.sum())
    if total <= 1e-12:
        return "no start-value gap"
    order = np.argsort(-loss)
    carried = np.cumsum(loss[order]) / total
    half = order[: int(np.searchsorted(carried, 0.5)) + 1]
    start = np.array(env.layout.cell(env.layout.start_state))
    far = max(int(np.abs(np.array(env.layout.cell(int(s))) - start).max()) for s in half)
    return (
        f"half of the final start-value gap in {half.size} cells (all within {far} cells of the start), "
        f"80% in {int(np.searchsorted(carried, 0.8)) + 1}"
    )


def run(
    n: int, steps: int, n_envs: int, recency: int | None, seed: int, checks: int, refresh_returns: int | None = None
) -> dict:
    env = envs.GridWorldEnv(**open_grid(n))
    t = time.perf_counter()
    solution = value_iteration(env, gamma=GAMMA)
    dp_seconds = time.perf_counter() - t
    kwargs: dict = {} if recency is None else {"recency": recency}
    kwargs["refresh_returns"] = refresh_returns
    vec = envs.GridWorldVecEnv(n_envs, seed=seed, exploring_starts=True, **open_grid(n))
    model = MonteCarloControl("TabularPolicy", vec, gamma=GAMMA, seed=seed, **kwargs)
    watch = ScaleWatch(env, solution.Q, max(n_envs, steps // checks))
    model.learn(steps, callback=watch)
    where = where_the_gap_sits(env, solution.Q, model.greedy_policy.copy())
    optimum = float(solution.V[env.layout.start_state])
    return {
        "n": n,
        "free": int(np.count_nonzero(env.layout.kind == FREE)),
        "recency": model.recency_in_use,
        "refresh": refresh_returns,
        "n_envs": n_envs,
        "rows": watch.rows,
        "optimum": optimum,
        "dp_seconds": dp_seconds,
        "episodes": model._episode_num,
        "where": where,
    }


def report(result: dict) -> None:
    name = "4x3" if result["n"] == 0 else f"{result['n']}x{result['n']}"
    print(
        f"\n{name}: {result['free']} free cells, recency {result['recency']}, refresh_returns {result['refresh']}, "
        f"{result['n_envs']} envs, "
        f"DP {result['dp_seconds']:.2f} s, optimal start value {result['optimum']:.4f}"
    )
    print("  steps        seconds  share optimal  start value  gap")
    for steps, seconds, share, value in result["rows"]:
        gap = result["optimum"] - value
        print(f"  {steps:>11,}  {seconds:7.1f}  {share:13.3f}  {value:11.4f}  {gap:.4f}")
    print(f"  {result['where']}")


def save_png(results: list[dict], path: Path) -> None:
    """Share of cells optimal and start-value gap, against seconds (top) and env steps (bottom)."""
    from matplotlib.figure import Figure

    from sb3_mc.common.atomic import atomic_path

    fig = Figure(figsize=(10, 7.5), layout="constrained")
    axes = fig.subplots(2, 2)
    for result in results:
        name = "4x3" if result["n"] == 0 else f"{result['n']}x{result['n']}"
        label = f"{name}, recency {result['recency']}" + ("" if result.get("refresh") is None else ", refresh")
        steps = [row[0] for row in result["rows"]]
        seconds = [row[1] for row in result["rows"]]
        shares = [row[2] for row in result["rows"]]
        gaps = [max(result["optimum"] - row[3], 1e-6) / abs(result["optimum"]) for row in result["rows"]]
        for axis_row, x in ((axes[0], seconds), (axes[1], steps)):
            axis_row[0].plot(x, shares, marker=".", label=label)
            axis_row[1].plot(x, gaps, marker=".", label=label)
    for axis_row, xlabel, xscale in ((axes[0], "seconds of learn", "linear"), (axes[1], "env steps", "log")):
        axis_row[0].set(xlabel=xlabel, xscale=xscale, ylabel="share of cells optimal (within 1e-3)", ylim=(0, 1.02))
        axis_row[1].set(xlabel=xlabel, xscale=xscale, ylabel="start-value gap / |optimum|", yscale="log")
    axes[0][0].legend(fontsize=8)
    with atomic_path(path) as temporary:
        fig.savefig(temporary, format="png", dpi=110)
    print(f"\nwrote {path}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[0, 10, 30], help="grid sizes N (0: the 4x3 world)")
    parser.add_argument("--steps", type=float, nargs="+", default=[2e6, 2e7, 8e7], help="budget per size")
    parser.add_argument("--recency", type=int, nargs="+", default=[None], help="recency values to compare")
    add_refresh_argument(parser)
    parser.add_argument("--n-envs", type=int, default=256)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--checks", type=int, default=16)
    parser.add_argument("--png", type=Path, default=None)
    args = parser.parse_args()
    budgets = args.steps if len(args.steps) == len(args.sizes) else [args.steps[0]] * len(args.sizes)
    results = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for n, steps in zip(args.sizes, budgets, strict=True):
            for recency in args.recency:
                for refresh in args.refresh_returns:
                    result = run(n, int(steps), args.n_envs, recency, args.seed, args.checks, refresh)
                    report(result)
                    results.append(result)
    if args.png is not None:
        save_png(results, args.png)


if __name__ == "__main__":
    main()
