"""How returns are averaged into the value tables: sample averages, time-weighted averages, constant alpha."""

from __future__ import annotations

import numpy as np

# Rescale the weight tables when the newest weight passes this (the ratios, all that matters, stay the same).
_MAX_WEIGHT = 1e150


class RecencyClock:
    """The weight of the returns of a batch: (t / t_ref) ** recency, t = episodes seen so far by the algorithm.

    Weighting by the time a return arrives, not by how many returns the entry already has, lets the returns of
    early policies fade even for actions that exploration rarely samples once they are no longer greedy.
    recency = 0 gives every return weight 1: the plain sample average.
    """

    def __init__(self, recency: int) -> None:
        self.recency = int(recency)
        self.t_ref = 1.0

    def weight(self, episodes_seen: int, weight_tables: list[np.ndarray]) -> float:
        """The current weight; rescales `weight_tables` in place (and t_ref) before it could overflow."""
        if self.recency == 0:
            return 1.0
        weight = (max(episodes_seen, 1) / self.t_ref) ** self.recency
        if weight > _MAX_WEIGHT:
            for table in weight_tables:
                table /= weight
            self.t_ref = float(max(episodes_seen, 1))
            weight = 1.0
        return weight


def accumulate(
    table: np.ndarray,
    weights: np.ndarray,
    counts: np.ndarray,
    keys: np.ndarray,
    returns: np.ndarray,
    alpha: float | None,
    weight: float = 1.0,
) -> np.ndarray:
    """Average `returns` into the flat `table` at `keys`, in place, and return the keys touched.

    alpha None: weighted averages; every return of this batch weighs `weight`, `weights` (flat, float64) holds
    each entry's total weight so far (with weight 1 throughout, that is the sample average, 1/n step sizes).
    alpha a float: constant step size, (1 - alpha)**m for m returns. `counts` always grows by the returns seen.
    All returns of a batch are accumulated at once with bincount: no Python loop over episodes or steps.
    """
    if keys.size == 0:
        return keys
    if table.size <= 65_536:
        n_new = np.bincount(keys, minlength=table.size)
        touched = np.flatnonzero(n_new)
        n_new = n_new[touched]
        sums = np.bincount(keys, weights=returns, minlength=table.size)[touched]
    else:
        touched, inverse, n_new = np.unique(keys, return_inverse=True, return_counts=True)
        sums = np.bincount(inverse, weights=returns, minlength=touched.size)
    mean = sums / n_new
    if alpha is None:
        old = weights[touched]
        total = old + weight * n_new
        keep = old / total
        weights[touched] = total
    else:
        keep = (1.0 - alpha) ** n_new
    table[touched] = keep * table[touched] + (1.0 - keep) * mean
    counts[touched] += n_new
    return touched
