"""How returns are averaged into the value tables: sample averages, recency-weighted averages, constant alpha."""

from __future__ import annotations

import numpy as np


def retained_weight(counts: np.ndarray, new: np.ndarray, recency: int) -> np.ndarray:
    """The weight the old estimate keeps when `new` returns join `counts` earlier ones.

    The i-th return of a table entry gets weight w_i = i (i+1) ... (i+recency-1), so the estimate after n
    returns is the weighted mean with total weight W(n) = n (n+1) ... (n+recency) / (recency+1), the
    same as the step size (1 + recency) / (n + recency) applied return by return. recency = 0 is the plain
    sample average (step size 1/n). Returns arriving in the same batch share the batch's weight.
    """
    old = counts.astype(np.float64)
    if recency == 0:
        return old / (old + new)
    j = np.arange(recency + 1, dtype=np.float64)[:, None]
    return np.prod((old + j) / (old + new + j), axis=0)


def effective_samples(counts: np.ndarray, alpha: float | None, recency: int) -> np.ndarray:
    """How many equally weighted returns an estimate is worth: (sum w)^2 / sum w^2 of its weights.

    For weights growing like i**recency that is about counts (2 recency + 1) / (recency + 1)**2; a constant
    step size alpha never gets past (2 - alpha) / alpha.
    """
    counts = counts.astype(np.float64)
    if alpha is None:
        return counts * (2 * recency + 1) / (recency + 1) ** 2
    return np.minimum(counts, (2.0 - alpha) / alpha)


def accumulate(
    table: np.ndarray,
    counts: np.ndarray,
    keys: np.ndarray,
    returns: np.ndarray,
    alpha: float | None,
    recency: int,
    table_sq: np.ndarray | None = None,
) -> np.ndarray:
    """Average `returns` into the flat `table` at `keys`, in place; `counts` (flat) grows. Returns the keys touched.

    alpha None: (recency-weighted) sample averages; a float: constant step size, (1 - alpha)**m for m returns.
    `table_sq`, if given, averages the squared returns the same way (for the spread of each estimate).
    All returns of a batch are accumulated at once with bincount: no Python loop over episodes or steps.
    """
    if keys.size == 0:
        return keys
    if table.size <= 65_536:
        n_new = np.bincount(keys, minlength=table.size)
        touched = np.flatnonzero(n_new)
        n_new = n_new[touched]
        sums = np.bincount(keys, weights=returns, minlength=table.size)[touched]
        if table_sq is not None:
            squares = np.bincount(keys, weights=returns * returns, minlength=table.size)[touched]
    else:
        touched, inverse, n_new = np.unique(keys, return_inverse=True, return_counts=True)
        sums = np.bincount(inverse, weights=returns, minlength=touched.size)
        if table_sq is not None:
            squares = np.bincount(inverse, weights=returns * returns, minlength=touched.size)
    mean = sums / n_new
    old_counts = counts[touched]
    if alpha is None:
        keep = retained_weight(old_counts, n_new, recency)
    else:
        keep = (1.0 - alpha) ** n_new
    table[touched] = keep * table[touched] + (1.0 - keep) * mean
    if table_sq is not None:
        table_sq[touched] = keep * table_sq[touched] + (1.0 - keep) * (squares / n_new)
    counts[touched] = old_counts + n_new
    return touched
