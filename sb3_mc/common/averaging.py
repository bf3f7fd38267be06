"""How returns are averaged into the value tables: sample averages, recency weights, constant alpha.

Recency, the same in all three algorithms: with `alpha=None` a return weighs tau**recency, tau the algorithm's
clock (`RecencyClock`) when the return arrives. The clock counts the episodes seen, t, slowed to
tau = t / (1 + t / H) so that it levels off at the horizon H (`recency_horizon`; None: never, tau = t).
recency 0 gives every return weight 1, the plain sample average (step size 1/n), whatever the clock.

Weighting by the time a return arrives, not by how many returns the entry already has, lets the returns of
early policies fade even for actions that exploration rarely samples once they are no longer greedy. Before
the horizon the weights keep about the last 1/recency of the run; past it new returns weigh alike, as in a
plain average, so the estimates' noise keeps falling and a policy that has settled stays put. Without a
horizon, weights t**recency over n returns are worth (2 recency + 1) / (recency + 1)**2 of n equal ones:
3/4 at recency 1, under 1/5 at recency 9.

The defaults, and why:

- `MonteCarloControl`: recency "auto" = 2 log10(state-action pairs), rounded, within 3..10 (`auto_recency`),
  and horizon "auto" = `RECENCY_LEVEL_OFF_PER_PAIR` episodes per state-action pair / recency. In generalised
  policy iteration the policy after a state keeps improving, so old returns underestimate every action, most
  of all one that is no longer greedy (it gets new returns only from exploring starts); the larger the world,
  the longer the policy keeps changing, hence the larger recency. A recency too large for a small world
  forgets too fast. The horizon puts the end of forgetting at a few hundred episodes per pair, whatever
  the recency.
- `OffPolicyMonteCarloControl`: recency 1, no horizon. The greedy target keeps changing, and the returns
  learnt under early greedy policies (long looping episodes with the large weights of long greedy tails)
  would stay in a plain weighted average (recency 0, the textbook's) for a very long time; weights t let
  them fade while keeping most of the later returns' worth, so no horizon is needed.
- `MonteCarloPrediction`: recency 0: the evaluated policy is fixed, so its returns do not change over time.
"""

from __future__ import annotations

import numpy as np

# Rescale the weight tables when the newest weight passes this (the ratios, all that matters, stay the same).
_MAX_WEIGHT = 1e150

#: Episodes per state-action pair, divided by the recency, after which the clock levels off with
#: recency_horizon="auto".
RECENCY_LEVEL_OFF_PER_PAIR = 600


def auto_recency(n_pairs: int) -> int:
    """recency="auto": 2 log10(state-action pairs), rounded, within 3..10 (3 for 48 pairs, 9 for 40,000)."""
    return int(min(10, max(3, round(2.0 * np.log10(max(n_pairs, 1))))))


def auto_horizon(n_pairs: int, recency: int) -> float:
    """recency_horizon="auto": `RECENCY_LEVEL_OFF_PER_PAIR` episodes per state-action pair, divided by the recency."""
    return RECENCY_LEVEL_OFF_PER_PAIR * n_pairs / max(recency, 1)


class RecencyClock:
    """The weight of the returns of a batch: (tau / t_ref) ** recency, tau = t / (1 + t / horizon), t = episodes
    seen so far by the algorithm (tau = t without a horizon); see the module docstring.

    :param recency: the exponent; 0 gives every return weight 1
    :param horizon: the number of episodes at which the clock levels off (None: never)
    """

    def __init__(self, recency: int, horizon: float | None = None) -> None:
        self.t_ref = 1.0
        self.configure(recency, horizon)

    def configure(self, recency: int, horizon: float | None) -> None:
        """Weigh from now on with this recency and horizon (a clock saved by an older version gets its horizon)."""
        self.recency = int(recency)
        self.horizon = None if horizon is None else float(horizon)

    def time(self, episodes_seen: float) -> float:
        """tau of the clock after `episodes_seen` episodes (at least 1)."""
        t = float(max(episodes_seen, 1))
        horizon = getattr(self, "horizon", None)
        return t if horizon is None else t / (1.0 + t / horizon)

    def weight(self, episodes_seen: float, weight_tables: list[np.ndarray]) -> float:
        """The current weight; rescales `weight_tables` in place (and t_ref) before it could overflow."""
        if self.recency == 0:
            return 1.0
        tau = max(self.time(episodes_seen), 1.0)
        weight = (tau / self.t_ref) ** self.recency
        if weight > _MAX_WEIGHT:
            for table in weight_tables:
                table /= weight
            self.t_ref = tau
            weight = 1.0
        return weight


# Tables up to this size are summed with a bincount over the whole table; larger ones over the distinct keys only.
_DENSE_SUMS = 65_536


def sums_by_key(keys: np.ndarray, size: int, *values: np.ndarray) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    """The distinct keys of a batch (sorted), how often each occurs, and each of `values` summed per key.

    One bincount per array over a table of `size` entries, or over the distinct keys when the table is large;
    no Python loop over the batch. The averaging of every algorithm (sample means, weighted importance sampling)
    starts from these sums.
    """
    if size <= _DENSE_SUMS:
        counts = np.bincount(keys, minlength=size)
        touched = np.flatnonzero(counts)
        return touched, counts[touched], [np.bincount(keys, weights=v, minlength=size)[touched] for v in values]
    touched, inverse, counts = np.unique(keys, return_inverse=True, return_counts=True)
    return touched, counts, [np.bincount(inverse, weights=v, minlength=touched.size) for v in values]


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
    touched, n_new, (sums,) = sums_by_key(keys, table.size, returns)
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
