"""Whether an env really starts its episodes in random states, as exploring starts need; a warning if not.

Exploring starts (Sutton & Barto 5.3) need every state to be a possible start. The algorithms make the first
action random; the start *state* is the env's business. An env that always starts in the same state learns Q
only along the greedy path, silently. What an env does is read where it says so (the `ExploringStarts`
wrapper, an `exploring_starts` flag, a toy-text `initial_state_distrib`) and otherwise watched: if the first
`WATCHED_STARTS` episodes all start in one state, the user is told, once, what to do.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from sb3_mc.common.exploring_starts import ExploringStarts, fixed_start_message
from sb3_mc.common.user_warnings import warn
from sb3_mc.common.vec_attrs import first_env_attr

__all__ = ["WATCHED_STARTS", "StartWatch", "env_randomizes_starts"]

WATCHED_STARTS = 100
_MISSING = object()


def env_randomizes_starts(env: Any) -> bool | None:
    """Whether a VecEnv's episodes start in random states: True, False, or None when it does not say."""
    try:
        if any(env.env_is_wrapped(ExploringStarts)):
            return True
    except (AttributeError, NotImplementedError, TypeError):
        pass
    for attr in ("exploring_starts", "initial_state_distrib"):
        value = getattr(env, attr) if hasattr(env, attr) else first_env_attr(env, attr, _MISSING)
        if value is _MISSING:
            continue
        if attr == "exploring_starts":
            return bool(value)
        return bool(np.count_nonzero(np.asarray(value)) > 1)
    return None


class StartWatch:
    """Collects the start states of the first episodes and warns once if they are all the same state."""

    def __init__(self, algorithm: str, watched: int = WATCHED_STARTS, control: bool = True) -> None:
        self.algorithm = algorithm
        self.control = control
        self.watched = watched
        self.first: int | None = None
        self.seen = 0
        self.done = False

    def add(self, states: np.ndarray) -> None:
        """The state indices of episodes that start now."""
        if self.done or states.size == 0:
            return
        if self.first is None:
            self.first = int(states[0])
        if np.any(states != self.first):
            self.done = True
            return
        self.seen += states.size
        if self.seen >= self.watched:
            self.done = True
            warn(
                fixed_start_message(
                    self.algorithm,
                    f"the first {self.seen} episodes all started in the same state (index {self.first}): the env "
                    "does not randomise its start",
                    self.control,
                ),
            )
