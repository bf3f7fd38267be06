"""Which actions a Q table makes optimal or greedy, with tolerances that make ties reproducible."""

from __future__ import annotations

from typing import cast

import numpy as np

from sb3_mc.dp.model import TabularModel

TIE_TOL = 1e-9  # actions within this of max_a Q(s, a) tie: each of them is optimal (greedy_policy takes the first)


def _row_max(Q: np.ndarray) -> np.ndarray:
    """``Q.max(axis=1)`` (nan propagates), column by column when there are few actions: several times faster."""
    if Q.shape[1] > 16:
        return Q.max(axis=1)
    best = Q[:, 0].copy()
    for a in range(1, Q.shape[1]):
        np.maximum(best, Q[:, a], out=best)
    return best


def optimal_actions(Q: np.ndarray, tol: float = TIE_TOL) -> np.ndarray:
    """Which actions are optimal: a bool (S, A) array, True where ``Q`` is within ``tol`` of its row maximum.

    With ``Q`` = Q*, every action of a tie counts (the open cells of a large grid can have two), where
    ``greedy_policy`` shows one of them. ``nan`` entries count as ``-inf`` (so a row of them all ties).
    """
    Q = np.asarray(Q, dtype=np.float64)
    if Q.ndim != 2 or Q.shape[1] == 0:
        raise ValueError(f"Q must have shape (S, A) with A >= 1, got {Q.shape}")
    if np.isnan(Q).any():
        Q = np.where(np.isnan(Q), -np.inf, Q)
    return Q >= (_row_max(Q) - tol)[:, None]


def greedy_policy(Q: np.ndarray, tol: float = TIE_TOL) -> np.ndarray:
    """Greedy policy of ``Q`` with reproducible tie-breaking.

    For each state, picks the lowest action index whose value is within ``tol`` of the row maximum, so
    floating-point noise between (near-)tied actions never changes the result. ``nan`` entries are treated
    as ``-inf``. Returns an int64 array of shape (S,).
    """
    return np.argmax(optimal_actions(Q, tol), axis=1).astype(np.int64)


def greedy_policy_that_ends(model: TabularModel, Q: np.ndarray, tol: float = TIE_TOL) -> np.ndarray:
    """A greedy policy of ``Q`` whose ties are broken towards the end of the episode (for gamma = 1).

    At gamma = 1 a zero-reward loop ties with the way out: in FrozenLake without slips, bumping into a wall has
    the same optimal value as moving on, and the lowest-index tie (:func:`greedy_policy`) can then loop forever,
    a policy worth 0 beside V* = 1. Here every state takes a near-best action (within ``tol``) that can lead, with
    positive probability, nearer the end: rank 0 are the states with a near-best action that can terminate,
    rank k + 1 those with one that can reach rank k. Such a policy ends with probability 1 wherever a near-best
    way to the end exists, so its value is V* there. States without one keep the lowest-index tie.
    """
    Q = np.asarray(Q, dtype=np.float64)
    tied = optimal_actions(Q, tol)
    S, A = tied.shape
    policy = np.argmax(tied, axis=1).astype(np.int64)
    P = model.P_csr
    ends = tied & (np.asarray(P.sum(axis=1)).reshape(S, A) < 1.0 - 1e-12)
    ranked = cast(np.ndarray, ends.any(axis=1))  # axis=1 of a 2-D array: an array, not a scalar
    policy[ranked] = np.argmax(ends[ranked], axis=1)
    frontier = ranked.copy()
    while frontier.any():
        nearer = tied & ((P @ frontier.astype(np.float64)).reshape(S, A) > 0.0) & ~ranked[:, None]
        frontier = nearer.any(axis=1)
        policy[frontier] = np.argmax(nearer[frontier], axis=1)
        ranked |= frontier
    return policy
