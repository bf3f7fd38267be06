"""Returns that go stale when the policy after them improves: the refresh rule of `MonteCarloControl`.

A pair's return runs on through the states after it. When one of those states changes its greedy action to a
better one, the pair's older returns were earned under the worse action: they underestimate the pair, and in
an average with their full weight they hold its estimate down until enough new returns outweigh them. Along
a long route each cell waits for the cells after it, so the wait adds up (on the 30x30 open grid the cells
along the walls were right for the policy of the cells after them, wrong for the optimal one).

The refresh rule: when an update changes a state's greedy action to one whose value is more than `gain` above
the old one's, every pair seen to lead into that state has its total weight capped at that of `returns` fresh
returns (the weight of the batch just learnt, times `returns`), so its old returns keep at most that much say
against the new ones. Which pairs lead where is learnt from the episodes, one step back (a step that stays in
its state does not count): no model of the env is needed. `MonteCarloControl(refresh_returns=None)`, the
default, turns it off.
"""

from __future__ import annotations

import numpy as np

from sb3_mc.common.episode_log import EpisodeBatch

__all__ = ["StaleReturns"]


class StaleReturns:
    """The steps seen from each pair into each state, and the pairs made stale by a state's greedy change.

    :param n_states: the number of state indices
    :param n_actions: the number of actions
    :param returns: the fresh returns' worth of weight a stale pair keeps
    :param gain: how much better a state's new greedy action must be, in return units, to make its lead-ins stale
    """

    def __init__(self, n_states: int, n_actions: int, returns: float, gain: float) -> None:
        self.n_pairs = n_states * n_actions
        self.n_actions = n_actions
        self.returns = float(returns)
        self.gain = float(gain)
        self.edges = np.zeros(0, dtype=np.int64)  # next state * n_pairs + pair, of every step seen; sorted, distinct
        self.caps = 0  # pairs capped so far

    def observe(self, batch: EpisodeBatch, keys: np.ndarray) -> None:
        """Add the steps of a batch (`keys`: state * n_actions + action of each step) to the edges seen."""
        steps = batch.valid[:-1] & batch.valid[1:]  # a step with a next step in the same episode
        pairs = keys[:-1][steps]
        following = batch.states[1:][steps]
        moved = following != pairs // self.n_actions
        codes = following[moved] * self.n_pairs + pairs[moved]
        if self.edges.size:  # keep the new ones only: a binary search each (after the first episodes, few are new)
            at = np.minimum(np.searchsorted(self.edges, codes), self.edges.size - 1)
            codes = codes[self.edges[at] != codes]
        if codes.size:
            codes = np.unique(codes)
            self.edges = np.insert(self.edges, np.searchsorted(self.edges, codes), codes)

    def stale(self, states: np.ndarray, old: np.ndarray, new: np.ndarray, q: np.ndarray) -> np.ndarray:
        """The distinct pairs seen to lead into the `states` whose greedy action an update just changed from `old`
        to `new` by more than `gain` (by the (states, actions) table `q`)."""
        risen = states[q[states, new] - q[states, old] > self.gain]
        if not risen.size:
            return risen
        first = np.searchsorted(self.edges, risen * self.n_pairs)
        last = np.searchsorted(self.edges, (risen + 1) * self.n_pairs)
        counts = last - first
        within = np.arange(int(counts.sum())) - np.repeat(np.cumsum(counts) - counts, counts)
        pairs = np.unique(self.edges[np.repeat(first, counts) + within] % self.n_pairs)
        self.caps += pairs.size
        return pairs
