"""Where off-policy returns are weighted (Sutton & Barto 5.7), for a whole batch of episodes at once.

The target policy is the greedy table (`greedy_policy`) as it is when the batch is learnt: the textbook's
"argmax_a Q(s, a), with ties broken consistently". A return G_t counts only in the tail of its episode that the
target could have produced: from the last step whose action is not the greedy one (that step included, as in the
textbook's loop, which updates it and then stops) to the end. Its importance weight is
W_t = prod_{k > t} pi(A_k|S_k) / b(A_k|S_k) = prod_{k > t} 1 / b(A_k|S_k), the target taking every later action
with probability 1. Weighted importance sampling then averages the returns with these weights:
C(s, a) += W, Q(s, a) += W / C(s, a) * (G - Q(s, a)).

Ties are those of the table, not of Q: counting every action tied for the best value as greedy would let actions
that an epsilon-greedy behaviour took with probability epsilon / n into the tails (weight n / epsilon a step),
and where untried actions tie at their initial value such tails multiply into weights that freeze Q for good.
"""

from __future__ import annotations

import numpy as np

from sb3_mc.common.averaging import sums_by_key


def greedy_steps(greedy: np.ndarray, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """Whether each (time, episode) step's action is the greedy table's action in its state."""
    return actions == greedy[states]


def tail_mask(greedy: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """The steps from each episode's last non-greedy step (included) to its end; whole episodes without one."""
    n_rows = valid.shape[0]
    off = valid > greedy  # valid and not greedy
    last = (off * np.arange(1, n_rows + 1)[:, None]).max(axis=0, initial=0) - 1  # -1: no such step
    return valid & (np.arange(n_rows)[:, None] >= last[None, :])


def importance_weights(behaviour: np.ndarray) -> np.ndarray:
    """W[t, k] = 1 / b[t+1, k] / b[t+2, k] / ... for a (time, episode) array of behaviour probabilities.

    The padding past each episode's end must be 1. The divisions run backwards in time, in the order of the
    textbook's `W <- W / b(A_t|S_t)` (one `divide.accumulate` over the batch), so the weights are exactly those
    of the per-step loop. Entries before an episode's tail are computed too (and ignored); they may overflow.
    """
    n_rows = behaviour.shape[0]
    if n_rows == 0:
        return np.ones_like(behaviour, dtype=np.float64)
    chain = np.empty(behaviour.shape, dtype=np.float64)
    chain[0] = 1.0
    chain[1:] = behaviour[:0:-1]
    with np.errstate(over="ignore"):
        np.divide.accumulate(chain, axis=0, out=chain)
    return chain[::-1]


def weighted_update(
    q: np.ndarray, c: np.ndarray, n: np.ndarray, keys: np.ndarray, weights: np.ndarray, returns: np.ndarray
) -> np.ndarray:
    """Weighted importance sampling of the returns into the flat tables `q`, `c` (cumulative weights) and `n`
    (returns seen), in place; returns the keys touched.

    The steps must come in the textbook's order (episode by episode, each backwards in time). `c` then gets
    exactly the sums of the per-step loop (`np.add.at` adds in order). `q` gets the same weighted mean in one
    step per entry: Q + (sum W) / C * (weighted mean of G - Q); an entry with one return this batch is updated
    exactly as the loop does, one with several agrees with the loop up to rounding.
    """
    if keys.size == 0:
        return keys
    touched, counts, (sum_w, sum_wg, sum_g) = sums_by_key(keys, q.size, weights, weights * returns, returns)
    np.add.at(c, keys, weights)
    single = counts == 1
    mean = np.where(single, sum_g, sum_wg / np.where(single, 1.0, sum_w))
    old = q[touched]
    q[touched] = old + sum_w / c[touched] * (mean - old)
    n[touched] += counts
    return touched
