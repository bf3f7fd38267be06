"""Value iteration: sparse Bellman sweeps, jumps to exact policy values at gamma < 1, and a polish to the optimum."""

from __future__ import annotations

import math

import numpy as np
import scipy.sparse as sp

from sb3_mc.dp.evaluation import _evaluate
from sb3_mc.dp.greedy_actions import _row_max, greedy_policy, greedy_policy_that_ends
from sb3_mc.dp.improvement import _improved_policy, _policy_iteration_rounds
from sb3_mc.dp.model import DPResult, ModelLike, TabularModel, _backup, _check_gamma
from sb3_mc.dp.reading import tabular_model

_SWEEPS_BEFORE_EVALUATION = 200  # value iteration at gamma < 1 may evaluate its greedy policy after this many sweeps
_STABILITY_INTERVAL = 10  # ... when that policy is the same as this many sweeps before
_POLISH_TOL = 1e-6  # value iteration ends on the exact optimum found from its sweeps if that is this close (relative)
_POLISH_ROUNDS = 100  # ... by at most this many rounds of policy iteration


class _Sweeper:
    """The backup of value iteration's sweeps, made cheaper: gamma folded into the matrix, R added in place."""

    def __init__(self, model: TabularModel, gamma: float) -> None:
        P = model.P_csr
        self.P_gamma = P if gamma == 1.0 else sp.csr_array((P.data * gamma, P.indices, P.indptr), shape=P.shape)
        self.R_flat = model.R.ravel()
        self.shape = model.R.shape

    def __call__(self, V: np.ndarray) -> np.ndarray:
        """Q (S, A) of V."""
        x = self.P_gamma @ V
        x += self.R_flat
        return x.reshape(self.shape)


def _evaluation_jump(
    model: TabularModel, V: np.ndarray, Q: np.ndarray, policy: np.ndarray | None, gamma: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """(V, Q, policy) moved to the exact value of the improved greedy policy of ``Q``; unchanged if it is the same.

    The improvement is policy iteration's (switch only for a gain above 1e-12), so that successive jumps cannot
    cycle between near-tied policies.
    """
    improved = _improved_policy(Q, policy)
    if improved is policy:
        return V, Q, policy
    V_pi = _evaluate(model, improved, gamma)[0]
    return V_pi, _backup(model, V_pi, gamma), improved


def _polished(model: TabularModel, V: np.ndarray, gamma: float, tol: float, known: tuple | None) -> np.ndarray:
    """The optimum to rounding, found from converged sweeps ``V`` by policy iteration from their greedy policy.

    Sweeps stop within about ``tol`` times the horizon of the optimum, and their greedy policy may miss a near
    tie. Policy iteration from that policy (or from the improvement of ``known = (policy, its value)``, the last
    evaluation jump's, which saves a solve when nothing improves) usually stops at once. Its V replaces the
    sweeps' V when it is finite, within 1e-6 (relative) of it and a Bellman fixed point to ``tol``: so at
    gamma = 1, where several fixed points can exist, the one the sweeps reached is what is returned.
    """
    # greedy at 1e-12, not 1e-9: near-ties that lose would cost rounds; from a jump's policy, its improvement
    start = _improved_policy(_backup(model, V, gamma), None if known is None else known[0])
    if known is not None and start is not known[0]:
        known = None
    found = _policy_iteration_rounds(model, start, gamma, _POLISH_ROUNDS, known)
    if found is None:
        return V
    V_pi, Q = found[0], found[1]
    if not np.isfinite(V_pi).all() or np.abs(V_pi - V).max() > _POLISH_TOL * max(1.0, float(np.abs(V).max())):
        return V
    return V_pi if float(np.abs(_row_max(Q) - V_pi).max()) < tol else V


def value_iteration(
    env_or_model: ModelLike, gamma: float = 1.0, tol: float = 1e-10, max_iterations: int = 100_000
) -> DPResult:
    """Optimal values by value iteration, starting from V = 0.

    Each sweep is ``Q = R + gamma * P_cont @ V; V = max_a Q`` (one sparse product); it stops once
    ``max |V_new - V| < tol``. ``iterations`` counts the sweeps. The sweeps' V is then polished: policy iteration
    from its greedy policy (exact sparse solves; usually one round) gives the optimum to rounding, which replaces
    V when it is finite, within 1e-6 (relative) of V and a Bellman fixed point to ``tol``. So V is exact, not only
    within about ``tol`` times the horizon. ``Q`` is recomputed from the final ``V`` and the policy is
    ``greedy_policy(Q)``, at ``gamma == 1`` :func:`greedy_policy_that_ends` (a tie with a zero-reward loop would
    otherwise be taken and never end).

    At ``gamma < 1``, when 200 sweeps have not converged (large worlds, gamma near 1, where plain sweeps would
    need thousands), the greedy policy is compared every 10 sweeps; once it is the same as 10 sweeps before,
    V jumps to the exact value of that policy (a sparse solve; actions switch as in policy iteration, only for
    a gain above 1e-12) and the sweeps go on from there: modified policy iteration under value iteration's
    stopping rule. After the first jump, jumps and sweeps only raise V towards the optimum, and the sweeps stop
    on it, usually right after the jump to an optimal policy.

    At ``gamma == 1`` there are no jumps. The sweeps converge when terminating is always possible and never
    worth avoiding (e.g. FrozenLake, CliffWalking); otherwise a RuntimeError is raised after ``max_iterations``
    sweeps. Caveat at ``gamma == 1`` with rewards of both signs: a zero-reward self-sustaining cycle can make VI
    settle on a Bellman fixed point that no policy achieves (then the sweeps' V is returned as it is);
    :func:`policy_iteration` (exact evaluation) is safer there.
    """
    gamma = _check_gamma(gamma)
    if not tol > 0:
        raise ValueError(f"tol must be > 0, got {tol}")
    if max_iterations < 1:
        raise ValueError(f"max_iterations must be >= 1, got {max_iterations}")
    model = tabular_model(env_or_model)
    sweep = _Sweeper(model, gamma)
    V = np.zeros(model.n_states)
    policy: np.ndarray | None = None  # the policy of the last evaluation jump
    known: tuple[np.ndarray, np.ndarray] | None = None  # that policy and its exact value
    last_greedy: np.ndarray | None = None  # the greedy policy at the last stability check
    iterations = 0
    delta = math.inf
    while not delta < tol:  # also keeps going (until max_iterations) on nan
        if iterations == max_iterations:
            raise RuntimeError(
                f"value iteration did not converge within {max_iterations} iterations "
                f"(last max |V_new - V| = {delta:.3g}, gamma = {gamma}); "
                "values may be unbounded at gamma = 1, try gamma < 1"
            )
        Q = sweep(V)
        if gamma < 1.0 and iterations >= _SWEEPS_BEFORE_EVALUATION and iterations % _STABILITY_INTERVAL == 0:
            greedy = greedy_policy(Q)
            if last_greedy is not None and np.array_equal(greedy, last_greedy):
                V, Q, jumped = _evaluation_jump(model, V, Q, policy, gamma)
                if jumped is not policy and jumped is not None:
                    policy, known = jumped, (jumped, V)
            last_greedy = greedy
        V_new = _row_max(Q)
        delta = float(np.max(np.abs(V_new - V)))
        V = V_new
        iterations += 1
    V = _polished(model, V, gamma, tol, known)
    Q = _backup(model, V, gamma)
    policy = greedy_policy_that_ends(model, Q) if gamma == 1.0 else greedy_policy(Q)
    return DPResult(V=V, Q=Q, policy=policy, iterations=iterations)
