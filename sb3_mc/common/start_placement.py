"""Putting copies of a VecEnv in chosen start states between steps, for a learner that picks where its episodes
start (MonteCarloControl's racing starts).

Two kinds of VecEnv can do it:

- a VecEnv with its own `placeable_starts()` and `place(indices, starts)` (sb3-mc's GridWorldVecEnv), which
  moves many copies at once;
- a DummyVecEnv or a SubprocVecEnv (inside VecMonitors or not) whose every env is wrapped in `ExploringStarts`
  or is one of sb3-mc's grid worlds: each copy whose episode has just begun is moved through the env's
  `place_start` (`env_method`, one call per copy). SB3's own resets inside `step` take no options, so
  `set_options` cannot carry a start into them; moving the copy after its reset and before its first step
  starts the same episode.

Any other VecEnv (a VecEnvWrapper that changes observations, such as VecNormalize; envs that cannot be placed)
cannot: `start_placer` gives None and the caller keeps uniform starts.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv, VecMonitor

from sb3_mc.common.exploring_starts import ExploringStarts, is_grid_world_id

__all__ = ["StartPlacer", "start_placer"]


class StartPlacer(Protocol):
    """What a learner needs to put copies in chosen starts."""

    def placeable_starts(self) -> np.ndarray:
        """The observations a copy can be put in."""
        ...

    def place(self, indices: np.ndarray, starts: np.ndarray, observations: Any) -> Any:
        """Put copies `indices` in `starts` (copies whose episode has just begun); every copy's observation."""
        ...


class _NativePlacer:
    """A VecEnv's own `place`: many copies at once."""

    def __init__(self, env: Any, starts: np.ndarray) -> None:
        self.env, self.starts = env, starts

    def placeable_starts(self) -> np.ndarray:
        return self.starts

    def place(self, indices: np.ndarray, starts: np.ndarray, observations: Any) -> Any:
        return self.env.place(indices, starts)


class _WrapperPlacer(_NativePlacer):
    """Each env's `place_start`, one copy after the other."""

    def place(self, indices: np.ndarray, starts: np.ndarray, observations: Any) -> Any:
        placed = np.array(observations, copy=True)
        for i, start in zip(np.asarray(indices).tolist(), np.asarray(starts).tolist(), strict=True):
            (placed[i],) = self.env.env_method("place_start", start, indices=[i])
        return placed


def _every_env_places(env: VecEnv) -> bool:
    """Whether every env has `place_start`, asked without calling a method an env may lack (a SubprocVecEnv's
    worker would die of the AttributeError)."""
    if all(env.env_is_wrapped(ExploringStarts)):
        return True
    return all(spec is not None and is_grid_world_id(spec.id) for spec in env.get_attr("spec"))


def start_placer(env: VecEnv | None) -> StartPlacer | None:
    """How to put `env`'s copies in chosen starts, or None if it cannot (see the module docstring)."""
    if env is None:
        return None
    own = getattr(env, "placeable_starts", None)
    if callable(own):
        starts = own()
        return None if starts is None else _NativePlacer(env, np.asarray(starts))
    while isinstance(env, VecMonitor):  # it only counts episodes: the copies below are where the starts are
        env = env.venv
    if type(env) not in (DummyVecEnv, SubprocVecEnv) or not _every_env_places(env):
        return None
    every = [np.asarray(starts) for starts in env.env_method("placeable_starts")]
    if any(starts.shape != every[0].shape or not np.array_equal(starts, every[0]) for starts in every):
        return None  # copies with different start states: a start chosen for one may not exist in another
    return _WrapperPlacer(env, every[0])
