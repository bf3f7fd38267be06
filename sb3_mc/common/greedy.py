"""Where the greedy policy is chosen from Q: the best action, exact ties broken at random (seeded)."""

from __future__ import annotations

import numpy as np

# Two Q values this close (relative to their size) are a tie.
TIE_TOL = 1e-12


def greedy_update(
    q: np.ndarray, current: np.ndarray, margin: float, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Which rows of a batch of states change their greedy action, and to what.

    `q` holds the (states, actions) rows of Q, `current` the greedy actions now. A row draws a new action,
    uniformly among the actions tied at the top, when the best beats the current one by more than `margin`
    (0: plain greedy) or when the current one is tied at the top with others: exact ties are broken at random
    at every update, so that a policy caught among equal values (a loop whose returns are all 0, actions
    never tried at their initial value) keeps moving instead of sticking to the lowest index. Returns (mask
    of the rows whose action changed, their new actions).
    """
    rows = np.arange(q.shape[0])
    best = q.max(axis=1)
    tol = TIE_TOL * np.maximum(1.0, np.abs(best))
    tied = q >= (best - tol)[:, None]
    beaten = best - q[rows, current] > margin + tol
    redraw = beaten | (tied[rows, current] & (tied.sum(axis=1) > 1))
    if not redraw.any():
        return redraw, current[redraw]
    draws = np.where(tied[redraw], rng.random((int(redraw.sum()), q.shape[1])), -1.0)
    new = draws.argmax(axis=1)
    moved = new != current[redraw]
    changed = np.zeros_like(redraw)
    changed[redraw] = moved
    return changed, new[moved]


def random_actions(rng: np.random.Generator, n_states: int, n_actions: int) -> np.ndarray:
    """A uniformly random action per state: the greedy policy before any return, with no action favoured."""
    return rng.integers(0, n_actions, size=n_states, dtype=np.int64)
