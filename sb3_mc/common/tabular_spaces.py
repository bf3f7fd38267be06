"""Mapping tabular observations (Discrete, MultiDiscrete, Tuple of Discrete) to one state index."""

from __future__ import annotations

import math
from typing import Any, cast

import numpy as np
from gymnasium import spaces

SUPPORTED = "Discrete, MultiDiscrete (1-D) or Tuple of Discrete observations and Discrete actions"

MIXING_APIS = (
    "predict() got a tuple (observation, info) instead of an observation: this looks like mixing Gym API "
    "(`obs, info = env.reset()`) with the SB3 VecEnv API (`obs = vec_env.reset()`); pass the observation alone"
)


def check_tabular_spaces(observation_space: spaces.Space, action_space: spaces.Space) -> None:
    """Raise a ValueError unless the spaces are tabular: what a Q table can be indexed by."""
    if not isinstance(action_space, spaces.Discrete):
        raise ValueError(f"the action space must be Discrete (tabular methods need {SUPPORTED}), got {action_space}")
    StateIndexer(observation_space)


class StateIndexer:
    """Numbers every observation of a tabular space 0..n_states-1 (row-major over the components).

    `start` offsets of Discrete and MultiDiscrete spaces are honoured, so `Discrete(3, start=-1)` maps -1, 0, 1
    to 0, 1, 2. Blackjack's `Tuple(Discrete(32), Discrete(11), Discrete(2))` has 704 states.
    """

    def __init__(self, space: spaces.Space) -> None:
        self.space = space
        if isinstance(space, spaces.Discrete):
            self.kind = "discrete"
            sizes, starts = [int(space.n)], [int(space.start)]
        elif isinstance(space, spaces.MultiDiscrete):
            if space.nvec.ndim != 1:
                raise ValueError(f"a MultiDiscrete observation space must be 1-D, got nvec of shape {space.nvec.shape}")
            self.kind = "multidiscrete"
            sizes, starts = [int(n) for n in space.nvec], [int(s) for s in np.broadcast_to(space.start, space.shape)]
        elif isinstance(space, spaces.Tuple) and len(space.spaces) > 0:
            if not all(isinstance(sub, spaces.Discrete) for sub in space.spaces):
                raise ValueError(
                    f"a Tuple observation space must hold only Discrete spaces, got {space}: tabular methods need "
                    f"{SUPPORTED}"
                )
            self.kind = "tuple"
            subs = cast("tuple[spaces.Discrete, ...]", space.spaces)  # checked just above
            sizes, starts = [int(s.n) for s in subs], [int(s.start) for s in subs]
        else:
            raise ValueError(f"unsupported observation space {space}: tabular methods need {SUPPORTED}")
        self.sizes = np.array(sizes, dtype=np.int64)
        self.starts = np.array(starts, dtype=np.int64)
        self.n_states = math.prod(sizes)  # Python ints: no int64 overflow for huge spaces
        self._offset = int(self.starts[0]) if self.kind == "discrete" else 0

    @property
    def offset(self) -> int:
        """The observation of state index 0 of a Discrete space (its `start`); 0 for the other kinds."""
        return self._offset

    def index_batch(self, obs: Any) -> np.ndarray:
        """State indices of a batch as a VecEnv returns it: the hot path of `learn`, checked cheaply.

        Integer arrays go straight through (with a range check); anything else must hold integers, so that an
        env's 2.7 is refused instead of being read as state 2. A ValueError names the env and the observation.
        """
        if self.kind == "discrete":
            if not (isinstance(obs, np.ndarray) and obs.dtype == np.int64 and obs.ndim == 1):
                obs = self._integers(obs).reshape(-1)
            states = obs - self._offset if self._offset else obs
            if states.size and (states.min() < 0 or states.max() >= self.n_states):
                self._refuse_batch(obs, (states < 0) | (states >= self.n_states))
            return states
        if self.kind == "tuple":
            obs = np.stack([self._integers(part).reshape(-1) for part in obs], axis=-1)
        else:
            obs = self._integers(obs)
        local = obs - self.starts
        outside = np.any((local < 0) | (local >= self.sizes), axis=-1)
        if outside.any():
            self._refuse_batch(obs, outside)
        return np.ravel_multi_index(tuple(local.T), tuple(self.sizes))

    def _integers(self, values: Any) -> np.ndarray:
        """`values` as int64, if they are integers (an integral float such as 3.0 too); ValueError otherwise."""
        array = np.asarray(values)
        if array.dtype.kind in "iu":
            return array.astype(np.int64, copy=False)
        if array.dtype.kind == "f" and np.all(np.isfinite(array)) and np.all(array == np.round(array)):
            return array.astype(np.int64)
        bad = array.reshape(-1)[:5].tolist()
        raise ValueError(
            f"the env returned observations that are not integers of {self.space}: {bad} (dtype {array.dtype})"
        )

    def _refuse_batch(self, obs: np.ndarray, outside: np.ndarray) -> None:
        envs = np.flatnonzero(np.asarray(outside).reshape(-1))
        i = int(envs[0])
        raise ValueError(
            f"env {i} returned observation {np.asarray(obs)[i].tolist()}, which is outside the observation space "
            f"{self.space} ({envs.size} env(s) did)"
        )

    def _refuse_foreign(self, obs: Any) -> None:
        """A ValueError for inputs that are no observation of any tabular space (what SB3's predict refuses too)."""
        if isinstance(obs, tuple) and len(obs) == 2 and isinstance(obs[1], dict):
            raise ValueError(MIXING_APIS)
        if isinstance(obs, dict):
            raise ValueError(f"predict() got a dict, but the observation space is {self.space}: {SUPPORTED}")
        if isinstance(obs, (str, bytes)) or obs is None:
            raise ValueError(f"predict() got {obs!r}, which is no observation of {self.space}")

    def index(self, obs: Any) -> tuple[np.ndarray, bool]:
        """State indices of one observation or a batch, checked; also whether the input was a batch."""
        self._refuse_foreign(obs)
        if self.kind == "discrete":
            arr = np.asarray(obs)
            if arr.ndim > 1:
                raise ValueError(
                    f"observation of shape {arr.shape} does not fit {self.space}: use shape () for one observation "
                    "or (n_envs,) for a batch"
                )
            vectorized = arr.ndim == 1
            parts = arr.reshape(-1, 1)
        elif self.kind == "multidiscrete":
            arr = np.asarray(obs)
            if arr.shape == self.space.shape:
                vectorized, parts = False, arr.reshape(1, -1)
            elif arr.ndim == 2 and arr.shape[1:] == self.space.shape:
                vectorized, parts = True, arr
            else:
                raise ValueError(f"observation of shape {arr.shape} does not fit {self.space}")
        else:
            rows = isinstance(obs, list) and bool(obs) and all(isinstance(o, (tuple, list)) for o in obs)
            if isinstance(obs, np.ndarray) and obs.ndim == 2:
                vectorized, parts = True, obs
            elif rows:  # a list of observations, as a 2-D array is (a tuple of arrays is one array per component)
                if any(len(o) != len(self.sizes) for o in obs):
                    raise ValueError(f"observations {obs!r} do not all fit {self.space}")
                vectorized, parts = True, np.asarray(obs)
            elif isinstance(obs, (tuple, list)) and len(obs) == len(self.sizes):
                arrays = [np.asarray(p) for p in obs]
                vectorized = any(a.ndim >= 1 for a in arrays)
                parts = np.stack([a.reshape(-1) for a in arrays], axis=-1)
            elif isinstance(obs, np.ndarray) and obs.shape == (len(self.sizes),):
                vectorized, parts = False, obs.reshape(1, -1)
            else:
                raise ValueError(f"observation {obs!r} does not fit {self.space}")
        if parts.dtype.kind not in "iu":
            kind = {"b": "booleans", "f": "floats"}.get(parts.dtype.kind, f"not numbers (dtype {parts.dtype})")
            raise ValueError(
                f"observation {obs!r} is made of {kind}; observations of {self.space} are integers"
                if parts.dtype.kind in "bf"
                else f"observation {obs!r} is not made of numbers (dtype {parts.dtype}); the space is {self.space}"
            )
        parts = parts.astype(np.int64)
        local = parts - self.starts
        if np.any(local < 0) or np.any(local >= self.sizes):
            raise ValueError(f"observation {obs!r} is outside the observation space {self.space}")
        return np.ravel_multi_index(tuple(local.T), tuple(self.sizes)), vectorized

    def observation(self, state: int) -> Any:
        """The observation of a state index (an int, a tuple or an array, as the space has them)."""
        local = np.unravel_index(int(state), tuple(self.sizes))
        values = [int(v) + int(s) for v, s in zip(local, self.starts, strict=True)]
        if self.kind == "discrete":
            return values[0]
        if self.kind == "tuple":
            return tuple(values)
        return np.array(values, dtype=self.space.dtype)


def copy_observations(batch: Any) -> Any:
    """A writable copy of a VecEnv's batch of observations (an array, or a tuple of arrays for Tuple spaces)."""
    if isinstance(batch, tuple):
        return tuple(np.array(part, copy=True) for part in batch)
    return np.array(batch, copy=True)


def set_observation(batch: Any, i: int, observation: Any) -> None:
    """Put one env's observation into row `i` of a batch made by `copy_observations`."""
    if isinstance(batch, tuple):
        for part, value in zip(batch, observation, strict=True):
            part[i] = value
    else:
        batch[i] = observation
