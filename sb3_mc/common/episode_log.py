"""Where the steps of running episodes are kept until the episodes finish."""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from typing import TypeVar

import numpy as np


@dataclass
class EpisodeBatch:
    """Finished episodes as (time, episode) arrays padded past each episode's length (`valid` is False there)."""

    states: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    valid: np.ndarray
    lengths: np.ndarray
    envs: np.ndarray

    def subset(self, keep: np.ndarray) -> EpisodeBatch:
        """The episodes where `keep` is True, trimmed to the longest of them (of the same class, every field)."""
        longest = int(self.lengths[keep].max()) if keep.any() else 0
        per_step = {f.name: getattr(self, f.name)[:longest, keep] for f in fields(self) if f.name not in _PER_EPISODE}
        return replace(self, lengths=self.lengths[keep], envs=self.envs[keep], **per_step)


def ring_positions(starts: np.ndarray, envs: np.ndarray, longest: int, capacity: int, n_envs: int) -> np.ndarray:
    """Flat positions, in a (capacity, n_envs) ring, of the first `longest` steps of episodes starting at `starts`.

    A (longest, episodes) array: step t of episode k is row (starts[k] + t) % capacity of column envs[k]. One
    flat index per entry, so that a batch is gathered with 1-D `take`s (cheaper than 2-D fancy indexing).
    """
    first_rows = starts % capacity
    flat = first_rows[None, :] + np.arange(longest)[:, None]
    if int(first_rows.max(initial=0)) + longest > capacity:  # some rows wrap round the ring
        flat %= capacity
    flat *= n_envs
    flat += envs[None, :]
    return flat


# The fields of an `EpisodeBatch` (and its subclasses) with one entry per episode; the others are (time, episode).
_PER_EPISODE = ("lengths", "envs")

_Log = TypeVar("_Log", bound="EpisodeLog")  # `restore` gives a log of the class it is called on


class EpisodeLog:
    """A ring of the last `capacity` vectorized steps: row = step, column = env.

    Writing a step is three contiguous row writes. Each env's running episode is the stretch of its column
    since `start[env]`. A finished episode is only noted (`end`); its rows stay in the ring until the
    pending episodes are gathered together (`pop_pending`), so that learning can work on large batches.
    The ring doubles whenever a running or pending episode would otherwise be overwritten.

    With `wait_fraction` set, `due` is the step at which the oldest pending episodes (those that ended first) have
    waited that fraction of their (mean) length; None while nothing is pending or without a wait limit.
    """

    def __init__(self, n_envs: int, capacity: int = 256) -> None:
        self.n_envs = n_envs
        self.capacity = capacity
        # SB3 VecEnvs hand rewards over as float32, so float32 storage loses nothing; returns are float64.
        self.states = np.zeros((capacity, n_envs), dtype=np.int64)
        self.actions = np.zeros((capacity, n_envs), dtype=np.int32)
        self.rewards = np.zeros((capacity, n_envs), dtype=np.float32)
        self.t = 0
        self.start = np.zeros(n_envs, dtype=np.int64)
        self._oldest = 0
        self._pending: list[tuple[np.ndarray, np.ndarray, int, np.ndarray, np.ndarray | None]] = []
        self.n_pending = 0
        self.pending_steps = 0
        self.wait_fraction: float | None = None
        self.due: int | None = None

    def clear(self) -> None:
        """Forget every running and pending episode (the env was reset)."""
        self.t = 0
        self.start[:] = 0
        self._oldest = 0
        self._pending.clear()
        self.n_pending = 0
        self.pending_steps = 0
        self.due = None

    def lengths(self) -> np.ndarray:
        """Steps taken so far in each env's running episode."""
        return self.t - self.start

    def _true_oldest(self) -> int:
        oldest = int(self.start.min())
        if self._pending:
            oldest = min(oldest, min(int(pending[1].min()) for pending in self._pending))
        return oldest

    def append(self, states: np.ndarray, actions: np.ndarray, rewards: np.ndarray) -> None:
        if self.t - self._oldest >= self.capacity:
            self._oldest = self._true_oldest()
            if self.t - self._oldest >= self.capacity:
                self._grow()
        row = self.t % self.capacity
        self.states[row] = states
        self.actions[row] = actions
        self.rewards[row] = rewards
        self.t += 1

    def reward_sums(self, envs: np.ndarray) -> np.ndarray:
        """The sum of the rewards so far of each of these envs' running episodes (float64)."""
        lengths = self.t - self.start[envs]
        longest = int(lengths.max(initial=0))
        valid = np.arange(longest)[:, None] < lengths[None, :]
        flat = ring_positions(self.start[envs], envs, longest, self.capacity, self.n_envs)
        return np.where(valid, self.rewards.take(flat), 0.0).sum(axis=0, dtype=np.float64)

    def longest(self) -> int:
        """Length of the longest running episode."""
        return self.t - int(self.start.min())

    def may_have_reached(self, limit: int) -> bool:
        """Whether a running episode is `limit` steps long (cheap: most steps only compare two integers)."""
        if self.t - self._oldest < limit:
            return False
        self._oldest = self._true_oldest()
        return self.longest() >= limit

    def _grow(self) -> None:
        new_capacity = self.capacity * 2
        live = np.arange(self._oldest, self.t)
        old_rows, new_rows = live % self.capacity, live % new_capacity
        for name in ("states", "actions", "rewards"):
            old = getattr(self, name)
            new = np.zeros((new_capacity, self.n_envs), dtype=old.dtype)
            new[new_rows] = old[old_rows]
            setattr(self, name, new)
        self.capacity = new_capacity

    def end(self, envs: np.ndarray, truncated: np.ndarray, tails: np.ndarray | None = None) -> None:
        """The running episodes of `envs` end with the last appended step; their next episodes start now.

        `tails` (one per episode, float64) is added to each episode's last reward in the batch: what the rest of
        an episode that was not stepped to its end would have earned, discounted to that step.
        """
        starts = self.start[envs]
        steps = self.t * envs.size - int(starts.sum())  # the steps of these episodes, an exact integer
        if self.wait_fraction is not None and not self._pending and envs.size:
            self.due = self.t + max(1, int(self.wait_fraction * (steps / envs.size)))
        self._pending.append((envs, starts, self.t, truncated, tails))
        self.n_pending += envs.size
        self.pending_steps += steps
        self.start[envs] = self.t

    def drop(self, envs: np.ndarray) -> None:
        """Forget the running episodes of `envs` (nothing of them is learnt); their next episodes start now."""
        self.start[envs] = self.t

    def pop_pending(self) -> tuple[EpisodeBatch, np.ndarray]:
        """All pending episodes as one batch (in the order they ended), with their truncation flags."""
        ends: int | np.ndarray
        tails: np.ndarray | None
        if len(self._pending) == 1:
            envs, starts, end, truncated, tails = self._pending[0]
            ends = end
        else:
            envs = np.concatenate([p[0] for p in self._pending])
            starts = np.concatenate([p[1] for p in self._pending])
            ends = np.concatenate([np.full(p[0].size, p[2], dtype=np.int64) for p in self._pending])
            truncated = np.concatenate([p[3] for p in self._pending])
            tails = None
            if any(p[4] is not None for p in self._pending):
                tails = np.concatenate([np.zeros(p[0].size) if p[4] is None else p[4] for p in self._pending])
        self._pending.clear()
        self.n_pending = 0
        self.pending_steps = 0
        self.due = None
        lengths = ends - starts
        longest = int(lengths.max()) if lengths.size else 0
        valid = np.arange(longest)[:, None] < lengths[None, :]
        flat = ring_positions(starts, envs, longest, self.capacity, self.n_envs)
        batch = self._batch(starts, envs, lengths, valid, flat)
        if tails is not None:
            batch.rewards[lengths - 1, np.arange(lengths.size)] += tails
        return batch, truncated

    def _batch(
        self, starts: np.ndarray, envs: np.ndarray, lengths: np.ndarray, valid: np.ndarray, flat: np.ndarray
    ) -> EpisodeBatch:
        """The batch of the episodes of `envs` that began at `starts` (`flat`: their positions in the ring).

        A subclass that keeps more per step adds its arrays here (they start at the same steps).
        """
        return EpisodeBatch(
            states=self.states.take(flat),
            actions=self.actions.take(flat),
            rewards=np.where(valid, self.rewards.take(flat), np.float64(0.0)),  # float64: returns are summed in it
            valid=valid,
            lengths=lengths,
            envs=envs,
        )

    def running(self) -> dict[str, np.ndarray]:
        """The steps of the running episodes (no episode may be pending), as arrays to save and `restore`."""
        if self._pending:
            raise RuntimeError("pending episodes must be learnt from before the running ones are saved")
        lengths = self.lengths()
        longest = int(lengths.max(initial=0))
        valid = np.arange(longest)[:, None] < lengths[None, :]
        flat = ring_positions(self.start, np.arange(self.n_envs), longest, self.capacity, self.n_envs)
        return {
            "lengths": lengths.copy(),
            "states": np.where(valid, self.states.take(flat), 0),
            "actions": np.where(valid, self.actions.take(flat), 0),
            "rewards": np.where(valid, self.rewards.take(flat), 0.0).astype(np.float32),
        }

    @classmethod
    def restore(cls: type[_Log], running: dict[str, np.ndarray]) -> _Log:
        """A log whose running episodes are those of `running()` (what a saved model was in the middle of)."""
        lengths = np.asarray(running["lengths"], dtype=np.int64)
        longest = int(lengths.max(initial=0))
        log = cls(lengths.size, capacity=max(256, 2 * longest))
        # `running()` puts step k of every episode in row k; here all episodes end at row `longest` - 1.
        steps = np.maximum(np.arange(longest)[:, None] - (longest - lengths)[None, :], 0)
        rows = {
            name: np.take_along_axis(np.asarray(running[name]), steps, axis=0)
            for name in ("states", "actions", "rewards")
        }
        for t in range(longest):
            log.append(rows["states"][t], rows["actions"][t], rows["rewards"][t])
        log.start[:] = longest - lengths
        return log
