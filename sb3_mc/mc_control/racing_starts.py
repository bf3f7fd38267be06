"""Exploring starts that go where the doubt is: the start pair of each new episode chosen by a racing rule.

Uniform exploring starts give every (state, first action) pair the same share of episodes, but the pairs
whose value is far below their state's greedy action are settled after a few returns, while those close to
it need many (the number of returns to tell two actions apart grows as (sd / gap)**2). The racing rule
starts each new episode at the non-greedy pair that is the fewest standard errors below its state's greedy
action: z = (Q(s, greedy) - Q(s, a)) / sqrt(var(s, a) / n(s, a) + var(s, greedy) / n(s, greedy)), where n
counts the returns already in, the episodes started there and still running, and the starts allotted
before it in the same block (a block after each update), so that the starts until the next update spread
over the closest races. A share of the starts (`UNIFORM_SHARE`) stays uniform, so every pair keeps being
tried, and the first `WARM_UP_PER_PAIR` episodes per start pair are all uniform: early on the greedy policy
after the start is still poor and every estimate is far off, and racing then would spend the episodes on
races that do not matter yet. The variances are those of the plain first-visit returns of each pair, weighted
as the Q table weighs them (`recency`), and n is the effective number of those returns, (sum of weights)**2 /
sum of squared weights.
"""

from __future__ import annotations

import heapq
import math

import numpy as np

__all__ = ["RacingStarts", "UNIFORM_SHARE", "WARM_UP_PER_PAIR"]

#: The share of starts drawn uniformly among the start pairs even once racing has begun.
UNIFORM_SHARE = 0.35
#: Episodes per start pair (start states x actions) before racing begins; until then every start is uniform.
WARM_UP_PER_PAIR = 150
#: The closest races a block of starts is allotted among, and the least number of starts in a block.
CANDIDATES = 64


class RacingStarts:
    """The statistics of the racing rule and the choice of start pairs (see the module docstring).

    :param n_states: the number of state indices
    :param n_actions: the number of actions
    :param start_states: the state indices an episode can be started in
    """

    def __init__(self, n_states: int, n_actions: int, start_states: np.ndarray) -> None:
        self.n_actions = n_actions
        self.start_states = np.asarray(start_states, dtype=np.int64)
        size = n_states * n_actions
        self.counts = np.zeros(size)  # returns seen
        self.weights = np.zeros(size)  # their total weight, their squared weights, weighted sums and squares
        self.squared_weights = np.zeros(size)
        self.weighted_sums = np.zeros(size)
        self.weighted_squares = np.zeros(size)
        self.running = np.zeros(0, dtype=np.int64)  # the start pair of each copy's running episode (-1: none)
        self._spread: tuple[np.ndarray, np.ndarray] | None = None
        self._races: tuple | None = None  # (update, the race candidates and what their z is made of)
        self._block: np.ndarray | None = None  # the starts allotted after update _block_version, _block_used taken
        self._block_version, self._block_used = -1, 0
        self._states = np.repeat(self.start_states, n_actions)
        self._actions = np.tile(np.arange(n_actions), self.start_states.size)
        self._pairs = self._states * n_actions + self._actions

    def __setstate__(self, state: dict) -> None:
        """A record saved by an earlier version: what it lacks starts empty (worked out again when needed), and
        its own count of episodes in flight is dropped (they are counted from `running` now)."""
        state.pop("in_flight", None)
        empty = {"_spread": None, "_races": None, "_block": None, "_block_version": -1, "_block_used": 0}
        self.__dict__.update({**empty, **state})

    @property
    def warm_up(self) -> int:
        """Episodes seen before racing begins."""
        return WARM_UP_PER_PAIR * int(self._pairs.size)

    def record(self, keys: np.ndarray, returns: np.ndarray, weight: float = 1.0, rescale: float = 1.0) -> None:
        """Add the first-visit returns of a batch (`keys`: state * n_actions + action), each of weight `weight`.

        The weights are those of the Q table's averages (`RecencyClock`); `rescale` is the factor by which the
        clock has just divided the older weights (1: it has not).
        """
        if rescale != 1.0:
            self.weights /= rescale
            self.weighted_sums /= rescale
            self.weighted_squares /= rescale
            self.squared_weights /= rescale * rescale
        size = self.weights.size
        counts = np.bincount(keys, minlength=size)
        self.counts += counts
        self.weights += weight * counts
        self.squared_weights += weight * weight * counts
        self.weighted_sums += weight * np.bincount(keys, weights=returns, minlength=size)
        self.weighted_squares += weight * np.bincount(keys, weights=returns * returns, minlength=size)
        self._spread = None  # `choose` works the variances out again

    def cap(self, keys: np.ndarray, limit: float) -> None:
        """Scale the statistics of the pairs `keys` down to a total weight of at most `limit`, as the Q table's
        weights are (the refresh rule): their means, variances and effective counts stay as they are, and the
        returns that come next weigh more against them."""
        weights = self.weights[keys]
        over = weights > limit
        keys, scale = keys[over], limit / weights[over]
        self.weights[keys] = limit
        self.weighted_sums[keys] *= scale
        self.weighted_squares[keys] *= scale
        self.squared_weights[keys] *= scale * scale
        self._spread = None

    def _variances(self) -> tuple[np.ndarray, np.ndarray]:
        """Each pair's weighted return variance and effective number of returns, (sum w)**2 / sum w**2.

        Worked out once after each `record` (they change only there); pairs with fewer than 2 returns get the
        largest variance seen.
        """
        spread = self._spread
        if spread is None:
            w = self.weights
            seen = self.counts >= 2
            means = np.divide(self.weighted_sums, w, out=np.zeros_like(w), where=w > 0)
            variances = np.divide(self.weighted_squares, w, out=np.zeros_like(w), where=w > 0) - means**2
            prior = float(variances[seen].max()) if seen.any() else 1.0
            variances = np.where(seen, np.maximum(variances, 1e-12), max(prior, 1e-12))
            squared = self.squared_weights
            returns_in = np.divide(w * w, squared, out=np.zeros_like(w), where=squared > 0)
            spread = self._spread = (variances, returns_in)
        return spread

    def started(self, copies: np.ndarray, states: np.ndarray, actions: np.ndarray, n_envs: int) -> None:
        """The episodes of `copies` begin with these pairs (the episodes they ran before are done)."""
        if self.running.size != n_envs:
            self.running = np.full(n_envs, -1, dtype=np.int64)
        self.running[copies] = states * self.n_actions + actions

    def _running_counts(self) -> np.ndarray:
        """The episodes running now, counted at the pair each began with."""
        running = self.running[self.running >= 0]
        return np.bincount(running, minlength=self.weights.size).astype(float)

    def choose(
        self, count: int, q: np.ndarray, greedy: np.ndarray, rng: np.random.Generator, version: int = -1
    ) -> tuple[np.ndarray, np.ndarray]:
        """Start states and first actions of `count` new episodes, from Q (states x actions) and the greedy actions.

        `version` names the update Q and the statistics are at. The starts are allotted in blocks (at least
        `CANDIDATES`, and one start per copy), each counted in flight before the next is chosen, and handed out
        in order. A block is allotted anew when it runs out, or after an update once half of it is used: the
        starts follow the statistics within half a block (-1: allot `count` starts now).
        """
        block, used = self._block, self._block_used
        size = 0 if block is None else block.size
        if version < 0 or used + count > size or (self._block_version != version and 2 * used >= size):
            size = count if version < 0 else max(4 * count, CANDIDATES, self.running.size)
            block = self._block = self._allot_block(size, q, greedy, rng, version, 4 * count)
            self._block_version, used = version, 0
        assert block is not None  # allotted just now if there was none
        picked = block[used : used + count]
        self._block_used = used + count
        return self._states[picked], self._actions[picked]

    def _allot_block(
        self, size: int, q: np.ndarray, greedy: np.ndarray, rng: np.random.Generator, version: int, least: int
    ) -> np.ndarray:
        """`size` start pairs (positions in the start pairs): a uniform share, the others by the racing rule."""
        picked = rng.integers(0, self._pairs.size, size)  # the uniform share keeps these
        racing = np.flatnonzero(rng.random(size) >= UNIFORM_SHARE)
        in_flight = self._running_counts()
        races = self._candidates(q, greedy, version, least, in_flight)
        if races is not None and racing.size:
            index, gap, var, rest_var, pairs, greedy_pairs, returns_in, greedy_returns_in = races
            n = np.maximum(returns_in + in_flight[pairs], 1.0)
            rest = rest_var / np.maximum(greedy_returns_in + in_flight[greedy_pairs], 1.0)
            z = gap / np.sqrt(var / n + rest)
            picked[racing] = index[self._allot(racing.size, z, gap, var, n, rest)]
        return picked

    def _candidates(
        self, q: np.ndarray, greedy: np.ndarray, version: int, least: int, in_flight: np.ndarray
    ) -> tuple | None:
        """The closest races after update `version` (None: there is none), with the parts of their z that change
        only at updates."""
        cached = self._races
        if cached is not None and cached[0] == version >= 0 and cached[1] >= least:
            return cached[2]
        variances, returns_in = self._variances()
        flat_q = q.reshape(-1)
        pairs = self._pairs
        greedy_pairs = self._states * self.n_actions + greedy[self._states]
        gap = flat_q[greedy_pairs] - flat_q[pairs]
        rest_var = variances[greedy_pairs]
        var = variances[pairs]
        n = np.maximum(returns_in[pairs] + in_flight[pairs], 1.0)
        rest = rest_var / np.maximum(returns_in[greedy_pairs] + in_flight[greedy_pairs], 1.0)
        z = gap / np.sqrt(var / n + rest)
        index = np.flatnonzero(pairs != greedy_pairs)  # the greedy pair itself is no race
        size = max(CANDIDATES, least)
        if index.size > size:
            index = index[np.argpartition(z[index], size - 1)[:size]]
        races = None
        if index.size:
            races = (
                index, gap[index], var[index], rest_var[index], pairs[index], greedy_pairs[index],
                returns_in[pairs[index]], returns_in[greedy_pairs[index]],
            )  # fmt: skip
        self._races = (version, size, races)
        return races

    @staticmethod
    def _allot(
        count: int, z: np.ndarray, gap: np.ndarray, var: np.ndarray, n: np.ndarray, rest: np.ndarray
    ) -> np.ndarray:
        """One start after the other at the race of lowest z, each start counted in flight before the next
        (positions in the arrays given)."""
        heap = list(zip(z.tolist(), range(z.size), strict=True))
        heapq.heapify(heap)
        gaps, variances, counts, rests = gap.tolist(), var.tolist(), n.tolist(), rest.tolist()  # floats: no numpy
        extra = [0.0] * z.size
        out = np.empty(count, dtype=np.int64)
        for k in range(count):
            _, i = heapq.heappop(heap)
            out[k] = i
            extra[i] += 1.0
            heapq.heappush(heap, (gaps[i] / math.sqrt(variances[i] / (counts[i] + extra[i]) + rests[i]), i))
        return out
