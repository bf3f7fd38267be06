"""The infos of one step of a native VecEnv: the finished episodes as arrays, their info dicts built when read.

A step in which hundreds of episodes end would otherwise spend as long building their info dicts as on the
whole numpy step. `FinishedEpisodes` holds what those dicts say, one array entry per finished copy;
`StepInfos` is the list SB3 expects, whose dicts for the finished copies are built the first time anything
reads the list. A learner that reads the arrays (`StepInfos.finished`) never builds them.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

from envs.running_info import RUNNING_INFO

__all__ = ["FinishedEpisodes", "StepInfos", "build_before_use"]


@dataclass(frozen=True)
class FinishedEpisodes:
    """The episodes that ended in one step, in the order of their copies (one entry each).

    :param envs: the copies whose episode ended (int64, ascending)
    :param last_observations: the last observation of each: one array, or one array per part of a Tuple space
    :param truncated: whether the time limit cut it (bool)
    :param returns: its undiscounted return (float64)
    :param lengths: its number of steps (int64)
    :param seconds: seconds since the VecEnv was made, when the step ended (Monitor's "t")
    """

    envs: np.ndarray
    last_observations: np.ndarray | tuple[np.ndarray, ...]
    truncated: np.ndarray
    returns: np.ndarray
    lengths: np.ndarray
    seconds: float

    def episode(self, j: int) -> dict[str, Any]:
        """Monitor's `info["episode"]` of entry `j`: return rounded to 6 decimals, length, time."""
        return {"r": round(float(self.returns[j]), 6), "l": int(self.lengths[j]), "t": self.seconds}

    def info(self, j: int) -> dict[str, Any]:
        """DummyVecEnv's and Monitor's info of entry `j`."""
        last = self.last_observations
        observation = tuple(part[j].item() for part in last) if isinstance(last, tuple) else last[j].item()
        return {
            "TimeLimit.truncated": bool(self.truncated[j]),
            "terminal_observation": observation,
            "episode": self.episode(j),
        }


class _Unbuilt:
    """What a finished copy's slot holds until the list is read through Python (never seen that way)."""

    def __repr__(self) -> str:
        return "<episode info, built when the list is read>"


_UNBUILT = _Unbuilt()


class StepInfos(list):
    """The list of one info dict per copy: `RUNNING_INFO` for running copies, full dicts for finished ones.

    The finished copies' dicts are built the first time the list is read or changed in any way (indexing,
    iteration, `in`, comparison, copying, pickling, any list method); until then `finished` holds the same
    facts as arrays and `built` is False.
    """

    def __init__(self, n_envs: int, finished: FinishedEpisodes | None) -> None:
        items: list[Any] = [RUNNING_INFO] * n_envs
        if finished is not None:
            for i in finished.envs.tolist():
                items[i] = _UNBUILT
        super().__init__(items)
        self.finished = finished
        self.built = finished is None

    def build(self) -> None:
        """Put the finished copies' dicts in their slots (once)."""
        if self.built:
            return
        self.built = True
        finished = self.finished
        assert finished is not None  # built is True without finished episodes
        for j, i in enumerate(finished.envs.tolist()):
            list.__setitem__(self, i, finished.info(j))


def build_before_use(cls: type[Any], names: Iterable[str], pending: Callable[[Any], bool]) -> None:
    """Make each of the methods `names` of `cls`'s base container call `self.build()` first while `pending(self)`.

    For the containers here that hold records until they are read: every way of reading or changing them sees
    the built items. An argument of the same class (list methods read another list's items directly) is built
    too. A name the base container lacks is skipped.

    :param cls: the container class, a subclass of list or deque with a `build()` method
    :param names: the methods to wrap
    :param pending: whether an instance still has something to build (False while it is half-made: unpickling
        fills the container before it sets the attributes)
    """
    base = cls.__mro__[1]
    for name in names:
        if not hasattr(base, name):
            continue
        method = getattr(base, name)

        def built_first(self: Any, *args: Any, _method: Callable[..., Any] = method, **kwargs: Any) -> Any:
            if pending(self):
                self.build()
            for other in args:
                if isinstance(other, cls) and pending(other):
                    other.build()
            return _method(self, *args, **kwargs)

        built_first.__name__ = name
        built_first.__doc__ = method.__doc__
        setattr(cls, name, built_first)


build_before_use(
    StepInfos,
    (
        "__getitem__", "__iter__", "__reversed__", "__contains__", "__eq__", "__ne__", "__lt__", "__le__", "__gt__",
        "__ge__", "__repr__", "__add__", "__mul__", "__rmul__", "__iadd__", "__imul__", "__setitem__", "__delitem__",
        "__reduce_ex__", "__copy__", "index", "count", "copy", "append", "extend", "insert", "pop", "remove",
        "reverse", "sort", "clear",
    ),
    lambda infos: not getattr(infos, "built", True),
)  # fmt: skip
