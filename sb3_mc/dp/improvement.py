"""Policy iteration: exact evaluations and greedy improvements, with the zero-reward escape needed at gamma = 1."""

from __future__ import annotations

import numpy as np

from sb3_mc.dp.evaluation import _evaluate
from sb3_mc.dp.greedy_actions import _row_max, greedy_policy
from sb3_mc.dp.model import DPResult, ModelLike, TabularModel, _backup, _check_gamma
from sb3_mc.dp.reading import tabular_model

_IMPROVE_TOL = 1e-12  # policy iteration switches an action only for a gain larger than this


def _improved_policy(Q: np.ndarray, policy: np.ndarray | None) -> np.ndarray:
    """Policy iteration's improvement step: switch where the best action gains more than 1e-12 (relative).

    The new action is the lowest index within 1e-12 of the best; other states keep theirs. ``None`` (no policy
    yet) gives the greedy policy of ``Q`` at that tolerance.
    """
    if policy is None:
        return greedy_policy(Q, tol=_IMPROVE_TOL)
    current = Q[np.arange(Q.shape[0]), policy]
    threshold = _IMPROVE_TOL * np.maximum(1.0, np.abs(current))
    improve = _row_max(Q) > current + threshold
    if not improve.any():
        return policy
    return np.where(improve, greedy_policy(Q, tol=_IMPROVE_TOL), policy).astype(np.int64)


def _zero_reward_escape(model: TabularModel, V: np.ndarray, Q: np.ndarray, policy: np.ndarray) -> np.ndarray | None:
    """Second improvement test for undiscounted policy iteration, or None if it finds nothing.

    When greedy improvement stalls at gamma = 1, V solves the Bellman optimality equation, but that equation
    can have several solutions when zero-reward cycles exist: a group of states of value c < 0 may be able
    to keep itself going forever at reward 0 (value 0) using actions that only *tie* in Q. Find the largest
    set C of states with V < 0, each having a tied action with expected reward 0 whose continuation stays in
    C, and switch C to those actions; their value becomes 0, a strict improvement (nothing else decreases).
    """
    best = _row_max(Q)[:, None]
    candidate = (Q >= best - 1e-9 * np.maximum(1.0, np.abs(best))) & (model.R == 0.0)  # (S, A)
    in_set = (V < -_IMPROVE_TOL) & candidate.any(axis=1)
    if not in_set.any():
        return None
    S, A = model.n_states, model.n_actions
    entry_rows, entry_cols = model.entry_rows, model.P_csr.indices
    while True:
        # an action is usable if all its continuation mass stays inside the current set
        leaves = np.bincount(entry_rows, weights=~in_set[entry_cols], minlength=S * A).reshape(S, A) > 0
        usable = candidate & ~leaves
        new_set = in_set & usable.any(axis=1)
        if np.array_equal(new_set, in_set):
            break
        in_set = new_set
    if not in_set.any():
        return None
    return np.where(in_set, np.argmax(usable, axis=1), policy).astype(np.int64)


def _policy_iteration_rounds(
    model: TabularModel, policy: np.ndarray, gamma: float, max_rounds: int, known: tuple | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int] | None:
    """Policy iteration from ``policy``: (V, Q, policy, rounds), or None after ``max_rounds`` rounds.

    ``known = (policy, V)`` gives the value of the start policy when it is already known (gamma < 1 only).
    """
    for iteration in range(1, max_rounds + 1):
        if known is not None and iteration == 1:
            V = V_surrogate = known[1]
        else:
            V, V_surrogate = _evaluate(model, policy, gamma)
        Q = _backup(model, V_surrogate, gamma)
        improved = _improved_policy(Q, policy)
        if improved is not policy:
            policy = improved
            continue
        escaped = _zero_reward_escape(model, V_surrogate, Q, policy) if gamma == 1.0 else None
        if escaped is None:
            return V, Q, policy, iteration
        policy = escaped
    return None


def policy_iteration(env_or_model: ModelLike, gamma: float = 1.0, max_iterations: int = 10_000) -> DPResult:
    """Optimal values and policy by (exact) policy iteration.

    Starts from the greedy policy of one Bellman backup of V = 0 (``argmax_a R``), evaluates it exactly
    (as :func:`policy_evaluation`, a sparse solve) and improves greedily on ``Q = R + gamma P_cont V`` computed
    from a finite version of V, so that ``0 * inf`` never produces nan: infinite / nan values are replaced by
    +-1e12 (nan -> -1e12). The replacement is made at the never-terminating recurrent classes that cause the
    infinity, and states that merely *may* fall into one get the exact expectation of that (so a state that
    falls in with probability 0.01 scores about -1e10, not -1e12). A flat -1e12 for every infinite state can
    hide the way out when escaping requires passing through other currently-infinite states; the graded
    version does not.

    A state switches action only when the best action beats the current one by more than 1e-12 (relative to
    its magnitude when above 1), which guarantees termination; the new action is then the lowest index
    within 1e-12 of the best. Returns the final policy, its exact V (may contain +-inf at gamma = 1 when no
    policy can avoid an infinite outcome), Q from the finite V and the number of evaluate/improve rounds.

    At gamma = 1 the undiscounted Bellman equation can have several solutions when zero-reward cycles exist
    (a policy may stall at value c < 0 while the states could circle forever at value 0 using actions that
    only tie). When greedy improvement stalls, a second test looks for such a zero-reward closed set among
    the tied actions and switches to it (see ``_zero_reward_escape``) before declaring convergence.

    Each round is one sparse LU. From its start policy a large world can need many rounds (more the larger the
    grid); :func:`value_iteration`, which ends in policy iteration from a well-informed policy, is the faster way
    to the same optimum there.
    """
    gamma = _check_gamma(gamma)
    if max_iterations < 1:
        raise ValueError(f"max_iterations must be >= 1, got {max_iterations}")
    model = tabular_model(env_or_model)
    found = _policy_iteration_rounds(model, greedy_policy(model.R), gamma, max_iterations)
    if found is None:
        raise RuntimeError(
            f"policy iteration did not converge within {max_iterations} iterations (gamma = {gamma}); try gamma < 1"
        )
    V, Q, policy, iterations = found
    return DPResult(V=V, Q=Q, policy=policy, iterations=iterations)
