"""`CheckedObservations`: a wrapper that refuses observations that are no integer observation of the space.

A DummyVecEnv copies every observation into an int64 buffer for a Discrete space, so an env that returns 2.7
would reach the algorithm as state 2, silently. The algorithms wrap a single Gymnasium env they are given in
this check, which sees the env's own observations before any buffer does (a VecEnv's batches are checked
later, in `StateIndexer.index_batch`, for what survives its buffers).
"""

from __future__ import annotations

from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np

from sb3_mc.common.tabular_spaces import StateIndexer


def _is_integer(value: Any) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


class CheckedObservations(gym.Wrapper):
    """Raise a ValueError naming the step and the observation when the env returns one outside its space."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self._indexer = StateIndexer(env.observation_space)
        self._steps = 0

    def reset(self, **kwargs: Any) -> tuple[Any, dict]:
        obs, info = self.env.reset(**kwargs)
        self._steps = 0
        self._check(obs, "reset()")
        return obs, info

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        result = self.env.step(action)
        self._steps += 1
        self._check(result[0], f"step {self._steps} of the episode")
        return result

    def _check(self, obs: Any, where: str) -> None:
        indexer = self._indexer
        if indexer.kind == "discrete":
            ok = _is_integer(obs) and 0 <= int(obs) - indexer._offset < indexer.n_states
        elif indexer.kind == "tuple":
            ok = (
                isinstance(obs, tuple)
                and len(obs) == len(indexer.sizes)
                and all(_is_integer(v) for v in obs)
                and all(0 <= int(v) - s < n for v, s, n in zip(obs, indexer.starts, indexer.sizes, strict=True))
            )
        else:
            array = np.asarray(obs)
            ok = (
                array.dtype.kind in "iu"
                and array.shape == indexer.sizes.shape
                and bool(np.all((array - indexer.starts >= 0) & (array - indexer.starts < indexer.sizes)))
            )
        if not ok:
            raise ValueError(
                f"{self.env.unwrapped!r} returned the observation {obs!r} at {where}, which is not an observation of "
                f"its space {self.observation_space} (tabular methods need integer states inside it)"
            )


def checked(env: gym.Env) -> gym.Env:
    """`env` wrapped in `CheckedObservations` (once)."""
    wrapped = env
    while isinstance(wrapped, gym.Wrapper):
        if isinstance(wrapped, CheckedObservations):
            return env
        wrapped = wrapped.env
    return CheckedObservations(env)
