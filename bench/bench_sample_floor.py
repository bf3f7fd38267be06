"""How many returns Monte Carlo needs to tell a cell's best action from a worse one: the statistical floor.

For each grid world, exactly (dynamic programming, no sampling): the optimal action values Q*, and the variance
of the return of every state-action pair when the optimal policy is followed after it (the second moment of the
return solves a linear system like the value does). A worse action b of a cell (Q*(s, b) < V*(s) - 1e-3, the
tolerance of bench_scale) is told apart from the best at z standard errors once its estimate has
z**2 * Var(G | s, b) / gap**2 returns (the best action's returns are taken as free: it is greedy, so every
episode that passes the cell gives it one). No averaging of returns can do with fewer; a biased estimate needs more.

Exploring starts supply those returns: the env draws the start cell (uniformly over the free cells for
GridWorldVecEnv(exploring_starts=True)) and the algorithm draws the first action. A worse action is otherwise
never taken, so after E episodes it has had about E / (cells x 4) returns with uniform first actions, and at most
E / cells even if every start in its cell took it. Printed per world: the hardest cell, the episodes it needs
both ways, and how many cells the given budgets of episodes can settle.

The start value is a second floor: draw every worse action's estimate unbiased, Q*(s, b) plus normal noise of
the standard error its returns would have, give the best action its exact value, and evaluate the greedy policy
of those estimates exactly. With the returns uniform exploring starts give a worse pair in a budget (and ten
times as many) this prints the start-value gap of that policy, median and maximum of 20 draws: what averages
could at best do with only the returns of exploring starts. (MonteCarloControl does better in large worlds
because an action collects the returns of every passing episode while it is greedy, and worse because those
returns come from older policies.)

Both floors again for starts chosen by the algorithm (`start_rule="racing"` chooses them by the doubt): each
episode's start gives its pair one return, so the fewest episodes that give every worse pair of gap above a
tolerance its z**2 * Var / gap**2 returns is their sum, against the hardest pair's need times the number of
pairs with uniform starts. Printed at z = 2, and at the z that makes every such pair ranked right together with
probability 0.9 (independent normal estimates: Phi(z)**pairs = 0.9), for the tolerances of the benches (1e-3,
5e-3, 1e-2).

Run: python bench/bench_sample_floor.py [--sizes 0 10 30 100] [--budgets 0=30000,50000 30=3000000 ...]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.stats import norm

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_scale import GAMMA, NEAR_TIE, open_grid  # noqa: E402

import envs  # noqa: E402
from envs.layout import FREE, GridLayout  # noqa: E402
from sb3_mc.dp import DPResult, policy_evaluation, tabular_model, value_iteration  # noqa: E402

# Episodes of the budgets (4x3: 30k median and 50k max; the others: episodes that bench_scale's runs
# had finished after 60 s (30x30) and 10 minutes (100x100) on two cores).
DEFAULT_BUDGETS = {0: (30_000, 50_000), 10: (2_500_000,), 30: (3_000_000,), 100: (9_000_000,)}


def return_variance(env: envs.GridWorldEnv, policy: np.ndarray, gamma: float) -> tuple[np.ndarray, np.ndarray]:
    """Mean and variance of the return of every (state, action) when `policy` is followed afterwards.

    Outcome d of action a (probability transition[a, d]) moves to move[s, d] and earns reward_of there; the
    return after a terminal cell is 0. With V and M the first and second moments of the return from a state,
    M = sum_d p_d (r_d**2 + 2 gamma r_d V' + gamma**2 M'), one sparse solve like the value's.
    """
    layout: GridLayout = env.layout
    model = tabular_model(env)
    V = policy_evaluation(env, policy, gamma=gamma)
    live = ~layout.is_terminal & (layout.kind == FREE)
    cont_v = np.where(live, V, 0.0)

    def moments_of(second: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        first_q = np.zeros((layout.n_states, 4))
        second_q = np.zeros((layout.n_states, 4))
        for a in range(4):
            for d in np.flatnonzero(layout.transition[a] > 0.0):
                p, nxt = layout.transition[a, d], layout.move[:, d]
                r = layout.reward_of[nxt]
                first_q[:, a] += p * (r + gamma * cont_v[nxt])
                second_q[:, a] += p * (r * r + 2 * gamma * r * cont_v[nxt] + gamma * gamma * second[nxt])
        return first_q, second_q

    _, b = moments_of(np.zeros(layout.n_states))
    rhs = np.where(live, b[np.arange(layout.n_states), policy], 0.0)
    P_pi = model.policy_matrix(policy)
    system = (sp.identity(layout.n_states, format="csc") - gamma * gamma * P_pi).tocsc()
    M = np.where(live, spla.spsolve(system, rhs), 0.0)
    mean_q, second_q = moments_of(M)
    return mean_q, np.maximum(second_q - mean_q**2, 0.0)


def solved_world(n: int) -> tuple[envs.GridWorldEnv, DPResult, np.ndarray]:
    """The world of size n, its exact solution and the return variance of every pair under the optimal policy."""
    env = envs.GridWorldEnv(**open_grid(n))
    solution = value_iteration(env, gamma=GAMMA)
    _, var = return_variance(env, solution.policy, GAMMA)
    return env, solution, var


def floor(n: int, world: tuple[envs.GridWorldEnv, DPResult, np.ndarray], budgets: tuple[int, ...]) -> None:
    env, solution, var = world
    Q, V = solution.Q, solution.V
    free = np.flatnonzero((env.layout.kind == FREE) & ~env.layout.is_terminal)
    cells = free.size
    need = {2: np.zeros(cells), 3: np.zeros(cells)}
    hardest = (0.0, -1, -1, 0.0, 0.0)
    for i, s in enumerate(free):
        worse = np.flatnonzero(Q[s] < V[s] - NEAR_TIE)
        if worse.size == 0:
            continue
        gaps = V[s] - Q[s, worse]
        per_action = var[s, worse] / gaps**2
        for z in need:
            need[z][i] = z * z * per_action.max()
        j = int(per_action.argmax())
        if per_action[j] > hardest[0]:
            hardest = (float(per_action[j]), int(s), int(worse[j]), float(gaps[j]), float(np.sqrt(var[s, worse[j]])))
    name = "4x3" if n == 0 else f"{n}x{n}"
    _, s, b, gap, sd = hardest
    row, col = env.layout.cell(s)
    print(f"\n{name}: {cells} free cells, median return sd {np.median(np.sqrt(var[free])):.3f}")
    print(
        f"  hardest cell ({row}, {col}), action {b}: gap {gap:.4f}, return sd {sd:.3f}; returns needed "
        f"{need[2].max():,.0f} (z=2) / {need[3].max():,.0f} (z=3)"
    )
    print(
        f"  episodes for them: {need[2].max() * cells * 4:,.0f} / {need[3].max() * cells * 4:,.0f} with uniform first "
        f"actions, {need[2].max() * cells:,.0f} / {need[3].max() * cells:,.0f} if every start there took that action"
    )
    for budget in budgets:
        uniform = budget / (cells * 4)
        print(
            f"  after {budget:,} episodes ({uniform:,.0f} returns per pair from uniform exploring starts): cells "
            f"settled at z=2 {np.mean(need[2] <= uniform):.3f}, at z=3 {np.mean(need[3] <= uniform):.3f}"
        )


TOLERANCES = (NEAR_TIE, 5e-3, 1e-2)


def chosen_starts_floor(n: int, world: tuple[envs.GridWorldEnv, DPResult, np.ndarray]) -> None:
    """Episodes that separate every worse pair above each tolerance: chosen starts (the sum) against uniform."""
    env, solution, var = world
    Q, V = solution.Q, solution.V
    free = np.flatnonzero((env.layout.kind == FREE) & ~env.layout.is_terminal)
    gaps = V[free][:, None] - Q[free]
    for tol in TOLERANCES:
        worse = gaps > tol
        ratio = var[free][worse] / gaps[worse] ** 2
        if ratio.size == 0:
            continue
        joint = float(norm.ppf(0.9 ** (1 / ratio.size)))
        parts = []
        for z in (2.0, joint):
            parts.append(
                f"z={z:.2f}: chosen {z * z * ratio.sum():,.0f}, uniform {z * z * ratio.max() * free.size * 4:,.0f}"
            )
        print(f"  episodes to separate the {ratio.size} pairs more than {tol:g} worse: " + "; ".join(parts))


def start_gap_with_noise(
    env: envs.GridWorldEnv,
    q_star: np.ndarray,
    best: np.ndarray,
    var: np.ndarray,
    returns: float,
    draws: int = 20,
) -> tuple[float, float]:
    """Median and maximum relative start-value gap of greedy policies of unbiased estimates (see the docstring)."""
    rng = np.random.default_rng(0)
    rows = np.arange(best.size)
    live = (env.layout.kind == FREE) & ~env.layout.is_terminal
    start = env.layout.start_state
    optimum = q_star[start].max()
    gaps = []
    for _ in range(draws):
        estimate = q_star + rng.standard_normal(q_star.shape) * np.sqrt(var / returns)
        estimate[rows, best] = q_star[rows, best]
        policy = np.where(live, estimate.argmax(axis=1), best)
        gaps.append(max(optimum - policy_evaluation(env, policy, gamma=GAMMA)[start], 0.0) / abs(optimum))
    return float(np.median(gaps)), float(np.max(gaps))


def start_floor(world: tuple[envs.GridWorldEnv, DPResult, np.ndarray], budgets: tuple[int, ...]) -> None:
    env, solution, var = world
    cells = np.count_nonzero((env.layout.kind == FREE) & ~env.layout.is_terminal)
    for budget in budgets:
        for factor in (1, 10):
            returns = factor * budget / (cells * 4)
            median, worst = start_gap_with_noise(env, solution.Q, solution.policy, var, returns)
            print(
                f"  start value from unbiased estimates with {returns:,.0f} returns per worse pair "
                f"({factor} x {budget:,} episodes of uniform exploring starts): "
                f"gap {median:.2%} median, {worst:.2%} max"
            )


def parse_budgets(items: list[str]) -> dict[int, tuple[int, ...]]:
    budgets = dict(DEFAULT_BUDGETS)
    for item in items:
        size, _, values = item.partition("=")
        budgets[int(size)] = tuple(int(float(v)) for v in values.split(","))
    return budgets


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", type=int, nargs="*", default=[0, 10, 30, 100], help="0 is the 4x3 world")
    parser.add_argument("--budgets", nargs="*", default=[], help="size=episodes[,episodes...]")
    args = parser.parse_args()
    budgets = parse_budgets(args.budgets)
    for n in args.sizes:
        world = solved_world(n)
        floor(n, world, budgets.get(n, ()))
        chosen_starts_floor(n, world)
        start_floor(world, budgets.get(n, ()))


if __name__ == "__main__":
    main()
