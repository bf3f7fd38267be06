"""SB3's `ep_info_buffer` (the last episodes' Monitor dicts) for envs that report finished episodes as arrays.

A native VecEnv's step in which hundreds of episodes end hands them over as one `FinishedEpisodes`; this
buffer keeps such records and builds the dicts of the last `maxlen` episodes only when the buffer is read
(the logs read it once per dump, a callback may read it at any step), so that a step costs the same however
many episodes end in it.
"""

from __future__ import annotations

from collections import deque
from typing import Any

from envs.step_infos import FinishedEpisodes, build_before_use

__all__ = ["EpisodeInfoBuffer"]


class EpisodeInfoBuffer(deque):
    """A `deque(maxlen=...)` of Monitor dicts (`{"r", "l", "t"}`) that also takes whole `FinishedEpisodes`.

    It is read and changed as a deque (every method first adds the dicts of the records it was given, in the
    order they came); `add` is what the learn loop calls.
    """

    def __init__(self, iterable: Any = (), maxlen: int | None = None) -> None:
        super().__init__(iterable, maxlen)
        self._records: list[FinishedEpisodes] = []
        self._unbuilt = 0

    def add(self, episodes: FinishedEpisodes) -> None:
        """Keep the episodes of one step; the records that newer ones push out of the window are dropped."""
        self._records.append(episodes)
        self._unbuilt += episodes.envs.size
        maxlen = self.maxlen
        while maxlen is not None and len(self._records) > 1 and self._unbuilt - self._records[0].envs.size >= maxlen:
            self._unbuilt -= self._records.pop(0).envs.size

    def build(self) -> None:
        """Append the dicts of the records kept so far, oldest first (only those that stay in the window)."""
        records, skip = self._records, self._unbuilt - (self.maxlen if self.maxlen is not None else self._unbuilt)
        self._records, self._unbuilt = [], 0
        for episodes in records:
            n = episodes.envs.size
            if skip >= n:
                skip -= n
                continue
            for j in range(max(skip, 0), n):
                deque.append(self, episodes.episode(j))
            skip = 0


build_before_use(
    EpisodeInfoBuffer,
    (
        "__getitem__", "__iter__", "__reversed__", "__contains__", "__len__", "__eq__", "__ne__", "__lt__", "__le__",
        "__gt__", "__ge__", "__repr__", "__add__", "__mul__", "__rmul__", "__iadd__", "__imul__", "__setitem__",
        "__delitem__", "__reduce__", "__reduce_ex__", "__copy__", "index", "count", "copy", "append", "appendleft",
        "extend", "extendleft", "insert", "pop", "popleft", "remove", "reverse", "rotate", "clear",
    ),
    lambda buffer: bool(getattr(buffer, "_records", None)),
)  # fmt: skip
