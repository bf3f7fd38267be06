"""Where returns are computed: discounted returns of a batch of episodes, and first-visit masks."""

from __future__ import annotations

from functools import lru_cache

import numpy as np

# Rows per block of the scaled reverse cumulative sum, chosen so that gamma**block stays far from underflow.
_MIN_SCALE = 1e-150


@lru_cache(maxsize=8)
def _scales(gamma: float, length: int) -> np.ndarray:
    """gamma**t for t < length (read-only; kept per gamma, so that most batches reuse it)."""
    scale = gamma ** np.arange(length, dtype=np.float64)
    scale.flags.writeable = False
    return scale


def discounted_returns(rewards: np.ndarray, gamma: float) -> np.ndarray:
    """G[t, k] = sum_{j >= t} gamma**(j - t) * rewards[j, k] for a (time, episode) array padded with zeros.

    Computed as a reverse cumulative sum of gamma**t * r_t divided by gamma**t: a few array operations for
    the whole batch instead of a Python loop over time. Long episodes are cut into blocks so that the
    scale gamma**t never underflows; each block adds the discounted return of the block after it.
    """
    n_rows = rewards.shape[0]
    if n_rows == 0:
        return np.zeros_like(rewards, dtype=np.float64)
    if gamma == 1.0:
        return np.cumsum(rewards[::-1], axis=0)[::-1]
    block = n_rows if gamma**n_rows > _MIN_SCALE else max(1, int(np.log(_MIN_SCALE) / np.log(gamma)))
    if block == n_rows:  # one block, nothing after it
        s = _scales(gamma, max(n_rows, 64))[:n_rows].reshape((n_rows,) + (1,) * (rewards.ndim - 1))
        returns = np.cumsum((rewards * s)[::-1], axis=0)[::-1]
        returns /= s
        return returns
    returns = np.empty(rewards.shape, dtype=np.float64)
    scale = _scales(gamma, block)
    carry = np.zeros(rewards.shape[1:], dtype=np.float64)
    end = n_rows
    while end > 0:
        begin = max(0, end - block)
        length = end - begin
        s = scale[:length].reshape((length,) + (1,) * (rewards.ndim - 1))
        part = np.cumsum((rewards[begin:end] * s)[::-1], axis=0)[::-1] / s
        part += (gamma ** np.arange(length, 0, -1, dtype=np.float64)).reshape(s.shape) * carry
        returns[begin:end] = part
        carry = part[0]
        end = begin
    return returns


def first_visit_mask(keys: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """True at the first occurrence of each key in each column (episode) among the valid entries.

    `keys` is a (time, episode) array of non-negative state or state-action ids; the result has the same
    shape. The valid entries are coded as (key, episode, time) in one integer and sorted (numpy's vectorised
    sort, no argsort): each run of equal (key, episode) then starts at the entry's first visit.
    """
    n_rows, n_cols = keys.shape
    where = np.flatnonzero(valid)  # time-major positions of the valid entries
    times, episodes = np.divmod(where, n_cols)
    codes = keys.ravel()[where]
    del where  # (in place from here on: a batch can hold millions of steps)
    codes *= n_cols
    codes += episodes
    codes *= n_rows
    codes += times
    del times, episodes
    codes.sort()
    pairs, times = np.divmod(codes, n_rows)
    del codes
    first = np.empty(pairs.size, dtype=bool)
    first[:1] = True
    np.not_equal(pairs[1:], pairs[:-1], out=first[1:])
    mask = np.zeros(n_rows * n_cols, dtype=bool)
    mask[times[first] * n_cols + pairs[first] % n_cols] = True
    return mask.reshape(n_rows, n_cols)


def sorted_unique(values: np.ndarray) -> np.ndarray:
    """The distinct values of a sorted 1-D array (np.unique without its sort)."""
    if values.size < 2:
        return values
    keep = np.empty(values.size, dtype=bool)
    keep[0] = True
    np.not_equal(values[1:], values[:-1], out=keep[1:])
    return values[keep]
