"""Where the behaviour probabilities of running episodes are kept, beside their steps, until the episodes finish.

Importance weights need b(A_t|S_t) as it was when the action was taken: an epsilon-greedy behaviour follows a
greedy policy that changes after every update, and an episode may span several updates. `BehaviourLog` is an
`EpisodeLog` that also records, for every appended step, the probabilities staged by the algorithm when it
chose the actions, and hands them out with the finished episodes (`BehaviourBatch.behaviour`, laid out as the
batch's other arrays). It keeps its own ring of probabilities, indexed by the log's step counter (it grows
on its own), and adds them to the log's batches in the log's `_batch` hook.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sb3_mc.common.episode_log import EpisodeBatch, EpisodeLog, ring_positions


@dataclass
class BehaviourBatch(EpisodeBatch):
    """An `EpisodeBatch` with the probability the behaviour took each action with (1 in the padding)."""

    behaviour: np.ndarray


class BehaviourLog(EpisodeLog):
    """An `EpisodeLog` whose steps carry the behaviour probability of their action (`stage` it before `append`)."""

    def __init__(self, n_envs: int, capacity: int = 256) -> None:
        super().__init__(n_envs, capacity)
        self.behaviour = np.ones((capacity, n_envs), dtype=np.float64)
        self._b_capacity = capacity
        self._b_oldest = 0
        self._staged: np.ndarray | None = None

    def stage(self, probabilities: np.ndarray) -> None:
        """The probabilities of the actions the next `append` records (one per env)."""
        self._staged = probabilities

    def clear(self) -> None:
        super().clear()
        self._b_oldest = 0

    def append(self, states: np.ndarray, actions: np.ndarray, rewards: np.ndarray) -> None:
        super().append(states, actions, rewards)
        t = self.t - 1
        if t - self._b_oldest >= self._b_capacity:
            self._b_oldest = self._true_oldest()
            if t - self._b_oldest >= self._b_capacity:
                self._grow_behaviour(t)
        staged, self._staged = self._staged, None
        self.behaviour[t % self._b_capacity] = np.nan if staged is None else staged

    def _grow_behaviour(self, t: int) -> None:
        capacity = self._b_capacity
        while t - self._b_oldest >= capacity:
            capacity *= 2
        live = np.arange(self._b_oldest, t)
        grown = np.ones((capacity, self.n_envs), dtype=np.float64)
        grown[live % capacity] = self.behaviour[live % self._b_capacity]
        self.behaviour, self._b_capacity = grown, capacity

    def _batch(
        self, starts: np.ndarray, envs: np.ndarray, lengths: np.ndarray, valid: np.ndarray, flat: np.ndarray
    ) -> BehaviourBatch:
        """The log's batch with the behaviour probabilities of its steps (from this log's own ring)."""
        batch = super()._batch(starts, envs, lengths, valid, flat)
        if self._b_capacity != self.capacity:
            flat = ring_positions(starts, envs, valid.shape[0], self._b_capacity, self.n_envs)
        behaviour = np.where(valid, self.behaviour.take(flat), 1.0)
        if np.isnan(behaviour.sum()):
            raise RuntimeError("BehaviourLog: a step was appended without its behaviour probability")
        return BehaviourBatch(**vars(batch), behaviour=behaviour)

    def pop_pending(self) -> tuple[BehaviourBatch, np.ndarray]:
        """The pending episodes (see `EpisodeLog.pop_pending`) with the behaviour probabilities of their steps."""
        batch, truncated = super().pop_pending()
        assert isinstance(batch, BehaviourBatch)  # made by _batch
        return batch, truncated

    def running(self) -> dict[str, np.ndarray]:
        """The running episodes' steps (`EpisodeLog.running`) and their behaviour probabilities ("behaviour")."""
        running = super().running()
        lengths = running["lengths"]
        longest = int(lengths.max(initial=0))
        valid = np.arange(longest)[:, None] < lengths[None, :]
        flat = ring_positions(self.start, np.arange(self.n_envs), longest, self._b_capacity, self.n_envs)
        running["behaviour"] = np.where(valid, self.behaviour.take(flat), 1.0)
        return running

    @classmethod
    def restore(cls, running: dict[str, np.ndarray]) -> BehaviourLog:
        """A log whose running episodes are those of `running()`, behaviour probabilities included."""
        log = super().restore(running)
        behaviour = np.asarray(running["behaviour"], dtype=np.float64)
        steps = np.arange(behaviour.shape[0])[:, None]
        valid = steps < np.asarray(running["lengths"])[None, :]
        times = log.start[None, :] + steps  # step k of env e's episode is the log's step start[e] + k
        envs = np.broadcast_to(np.arange(log.n_envs)[None, :], times.shape)
        log.behaviour[times[valid] % log._b_capacity, envs[valid]] = behaviour[valid]
        return log
