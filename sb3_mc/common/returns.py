"""Where returns are computed: discounted returns of a batch of episodes, and first-visit masks."""

from __future__ import annotations

import numpy as np

# Rows per block of the scaled reverse cumulative sum, chosen so that gamma**block stays far from underflow.
_MIN_SCALE = 1e-150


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
    returns = np.empty(rewards.shape, dtype=np.float64)
    scale = gamma ** np.arange(block, dtype=np.float64)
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
    shape. One stable sort of (episode, key) ids finds every first occurrence of the whole batch at once.
    """
    n_rows, n_cols = keys.shape
    span = int(keys.max(initial=0)) + 2
    ids = (keys.T + 1) + (np.arange(n_cols, dtype=np.int64) * span)[:, None]
    ids = np.where(valid.T, ids, 0).ravel()
    order = ids.argsort(kind="stable")
    ordered = ids[order]
    starts = np.empty(ordered.size, dtype=bool)
    starts[:1] = True
    np.not_equal(ordered[1:], ordered[:-1], out=starts[1:])
    mask = np.zeros(ids.size, dtype=bool)
    mask[order[starts]] = True
    return mask.reshape(n_cols, n_rows).T & valid
