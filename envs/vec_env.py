"""`GridWorldVecEnv`: many copies of the grid world stepped at once in numpy, as an SB3 VecEnv."""

from __future__ import annotations

import dataclasses
import inspect
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnvStepReturn

from envs import rendering
from envs.checks import LONGEST_EPISODE, check_positive_integer, check_seed
from envs.copy_view import CopyView
from envs.grid_world import GridWorldEnv
from envs.layout import ModelArrays
from envs.native_vec_env import NativeVecEnv

_PER_COPY_STATE = frozenset({"s", "lastaction"})

#: What `**world_kwargs` may hold: the world's own arguments of `GridWorldEnv` (render_mode is the VecEnv's).
WORLD_PARAMETERS = tuple(name for name in inspect.signature(GridWorldEnv).parameters if name != "render_mode")


class GridWorldCopy(CopyView, GridWorldEnv):  # type: ignore[override]  # a copy's shared attributes are read-only
    """Copy `index` of a `GridWorldVecEnv` as a `GridWorldEnv`: what `get_attr`, `set_attr`, `env_method` act on.

    Its own `s` (settable to a free, non-terminal cell: the next step starts there) and `lastaction`; the
    world all copies share (`layout`, `P`, `nrow`, `ncol`, the spaces, `exploring_starts`, the layout's
    parameters such as `step_reward`), read-only; any new attribute for this copy only; `render` draws it.
    """

    per_copy = ("s",)

    @property
    def s(self) -> int:
        return int(self._vec._state[self._index])

    @s.setter
    def s(self, state: int) -> None:
        self._vec._place(self._index, state)

    @property
    def lastaction(self) -> int | None:  # type: ignore[override]  # read-only on a copy: only step() sets it
        """The action of this copy's last step, None at the start of an episode (as `GridWorldEnv` has it)."""
        return self._vec._last_action(self._index)

    @property  # type: ignore[misc]  # read-only on a copy: the model is the VecEnv's
    def P(self) -> dict:
        """The model all copies share (`GridWorldEnv.P` is made on first use; so is this)."""
        return self._vec.P

    def model_arrays(self) -> ModelArrays | None:
        """The arrays of the model all copies share: the VecEnv's `model_arrays()`."""
        return self._vec.model_arrays()


class GridWorldVecEnv(NativeVecEnv):
    """`n_envs` grid worlds stepped together, with DummyVecEnv's conventions.

    Finished envs reset at once (with exploring starts, if enabled) and report
    `info["terminal_observation"]`, `info["TimeLimit.truncated"]` and a Monitor-style
    `info["episode"] = {"r": return, "l": length, "t": seconds since creation}`, so SB3's episode
    statistics work without a VecMonitor. `get_attr`, `set_attr` and `env_method` act on each copy as a
    `GridWorldEnv` (`GridWorldCopy`): `set_attr("s", 4, indices=[0, 1])` moves copies 0 and 1. Actions are
    refused as the scalar env refuses them: one integer 0-3 per copy, of an integer dtype (not bool, not float).
    The model of the world is the scalar env's: `P` and `model_arrays()`.

    :param n_envs: number of copies
    :param seed: seed of the random generator (the same seed gives the same trajectories)
    :param max_episode_steps: time limit per episode (1000, as the registered envs; at most 10**18), None for no
        limit
    :param render_mode: None or "rgb_array" (a tiled image of all copies) or "ansi"
    :param world_kwargs: the world's layout, exactly as `GridWorldEnv` takes it (rows, cols, obstacles,
        terminals, step_reward, transition, start, exploring_starts)
    """

    view_class = GridWorldCopy
    action_legend = "0 UP, 1 RIGHT, 2 DOWN, 3 LEFT"
    #: Measured (tracemalloc, a million copies) when every copy finishes each step (1,158: all are cut by the time
    #: limit at once, and the last step's infos are still held), rounded up; about 350 while few finish.
    bytes_per_copy = 1200

    def __init__(
        self,
        n_envs: int = 1,
        seed: int | None = None,
        max_episode_steps: int | None = 1000,
        render_mode: str | None = None,
        **world_kwargs: Any,
    ) -> None:
        n_envs = self.check_n_envs(n_envs)  # before the world is built, as are the other checks
        seed = check_seed(seed)
        if max_episode_steps is not None:
            max_episode_steps = check_positive_integer(max_episode_steps, "max_episode_steps", LONGEST_EPISODE, True)
        if render_mode not in (None, "rgb_array", "ansi"):
            raise ValueError(f"render_mode must be None, 'rgb_array' or 'ansi', got {render_mode!r}")
        unknown = sorted(set(world_kwargs) - set(WORLD_PARAMETERS))
        if unknown:
            raise ValueError(f"unknown world argument(s) {unknown}: the world takes {', '.join(WORLD_PARAMETERS)}")
        self._proto = GridWorldEnv(render_mode=render_mode, **world_kwargs)
        self.layout = self._proto.layout
        rendering.check_picture_fits(self.layout, render_mode, copies=n_envs)
        self.exploring_starts = self._proto.exploring_starts
        self.max_episode_steps = max_episode_steps
        self._layout_names = frozenset(self.layout.kwargs())
        self.world_names = frozenset(vars(self._proto)).union(self._layout_names, {"P"}) - _PER_COPY_STATE
        super().__init__(n_envs, self._proto.observation_space, self._proto.action_space, seed, render_mode)
        self.metadata: dict[str, Any] = {"render_modes": [render_mode] if render_mode else [], "render_fps": 4}
        n = self.num_envs
        self._state = np.full(n, self.layout.start_state, dtype=np.int64)
        self._ep_return = np.zeros(n)
        self._ep_length = np.zeros(n, dtype=np.int64)
        self._actions = np.zeros(n, dtype=np.int64)
        self._last_flat = np.zeros(n, dtype=np.int64)
        self._move = self.layout.move.ravel()
        self._keep = self.layout.alias_keep.ravel()
        self._alias = self.layout.alias_to.ravel()
        self._reward_of = self.layout.reward_of.astype(np.float32)
        self._reward64 = self.layout.reward_of
        self._is_terminal = self.layout.is_terminal
        self._start_states = self.layout.start_states
        self._is_start = np.zeros(self.layout.n_states, dtype=bool)
        self._is_start[self._start_states] = True

    # ------------------------------------------------------------------------------------ the model
    @property
    def P(self) -> dict:
        """The toy-text model `P[s][a]`, as on the scalar env."""
        return self._proto.P

    def model_arrays(self) -> ModelArrays | None:
        """The model as numpy arrays, as `GridWorldEnv.model_arrays` gives it (same contract), or None when `P` counts.

        The arrays are those of the env all copies share; None when that env's `P` was set or built, or when a
        subclass redefines `P`.
        """
        if type(self).P is not GridWorldVecEnv.P:
            return None
        return self._proto.model_arrays()

    # -------------------------------------------------------------------------------------- stepping
    def _starts(self, count: int) -> np.ndarray | int:
        """Start states of `count` new episodes, to assign into the state array (the fixed start as one int)."""
        if self.exploring_starts:
            return self._start_states[self._rng.integers(0, self._start_states.size, size=count)]
        return self.layout.start_state

    def _start_all(self) -> None:
        self._state[:] = self._starts(self.num_envs)
        self._ep_return[:] = 0.0
        self._ep_length[:] = 0

    def _check_start(self, start: Any) -> int:
        return self.layout.check_start_state(start)

    def _place(self, index: int, start: Any) -> None:
        self._state[index] = self.layout.check_start_state(start)

    def _observations(self) -> np.ndarray:
        return self._state.copy()

    def placeable_starts(self) -> np.ndarray:
        """The free, non-terminal cells: where `place` can put a copy (the cells exploring starts start in)."""
        return self._start_states.copy()

    def place(self, indices: np.ndarray, starts: np.ndarray) -> np.ndarray:
        """`NativeVecEnv.place` for many copies at once: every start checked, then one array write."""
        indices = np.asarray(indices, dtype=np.int64).reshape(-1)
        starts = np.asarray(starts).reshape(-1)
        if indices.size != starts.size:
            raise ValueError(f"place: {indices.size} copies but {starts.size} starts")
        n_states = self._is_start.size
        inside = (starts >= 0) & (starts < n_states) if starts.dtype.kind in "iu" else np.zeros(starts.size, bool)
        valid = inside.copy()
        valid[inside] = self._is_start[starts[inside]]
        if not valid.all():
            self.layout.check_start_state(starts[~valid][0].item())  # raises, naming it and what is allowed
        if indices.size and (indices.min() < -self.num_envs or indices.max() >= self.num_envs):
            self._indices(indices.tolist())  # raises, naming the index out of range
        self._state[indices] = starts
        return self._state.copy()

    def _last_action(self, index: int) -> int | None:
        """Copy `index`'s last action: `flat // 4` of the last step's `action * 4 + k` (k < 4), an array step_wait
        makes anew, so that keeping it costs nothing and a caller reusing its action array cannot change it."""
        return None if self._ep_length[index] == 0 else int(self._last_flat[index]) // 4

    def step_wait(self) -> VecEnvStepReturn:
        u = self._rng.random(self.num_envs) * 4.0
        k = u.astype(np.intp)
        flat = self._actions * 4 + k
        self._last_flat = flat
        executed = np.where(u - k < self._keep[flat], k, self._alias[flat])
        state = self._move[self._state * 4 + executed]
        rewards = self._reward_of[state]
        terminated = self._is_terminal[state]
        self._ep_length += 1
        self._ep_return += self._reward64[state]
        if self.max_episode_steps is None:
            dones = terminated
            truncated = None
        else:
            truncated = (self._ep_length >= self.max_episode_steps) > terminated  # at the limit and not terminated
            dones = terminated | truncated
        finished = np.flatnonzero(dones)
        infos = self._step_infos(
            finished,
            state[finished],
            None if truncated is None else truncated[finished],
            self._ep_return[finished],
            self._ep_length[finished],
        )
        if finished.size:
            state[finished] = self._starts(finished.size)
            self._ep_return[finished] = 0.0
            self._ep_length[finished] = 0
        self._state = state
        return state.copy(), rewards, dones, infos

    # ------------------------------------------------------------------------ what the copies share
    def _world_value(self, name: str) -> Any:
        return getattr(self.layout if name in self._layout_names else self._proto, name)

    def _spec(self) -> gym.envs.registration.EnvSpec:
        """`GridWorld-v0` with this world and time limit: `gym.make(spec)` makes one copy as a scalar env."""
        kwargs = {**self.layout.kwargs(), "exploring_starts": self.exploring_starts}
        if self.render_mode is not None:
            kwargs["render_mode"] = self.render_mode
        return dataclasses.replace(gym.spec("GridWorld-v0"), kwargs=kwargs, max_episode_steps=self.max_episode_steps)

    def _fixed_advice(self, name: str) -> str:
        if name == "exploring_starts":
            return (
                "all copies start by one rule; build GridWorldVecEnv(n_envs, exploring_starts=...) instead, or put "
                "copies in a cell with set_attr('s', state, indices=...) now or set_options({'start': state}) "
                "for the next reset()"
            )
        if name == "render_mode":
            return "all copies are drawn alike; build GridWorldVecEnv(n_envs, render_mode=...) instead"
        if name == "lastaction":
            return "it is the action of the copy's last step (None at the start of an episode); only step() sets it"
        return (
            f"it belongs to the world all {self.num_envs} copies share; build a GridWorldVecEnv with the world you "
            "want (GridWorldVecEnv(n_envs, rows=..., cols=..., obstacles=..., terminals=..., step_reward=..., "
            "transition=..., start=...))"
        )

    # ------------------------------------------------------------------------------------- pictures
    def get_images(self) -> Sequence[np.ndarray | None]:
        return [rendering.rgb(self.layout, int(s)) for s in self._state]

    def render(self, mode: str | None = None) -> np.ndarray | str | None:  # type: ignore[override]  # + 'ansi' text
        if (mode or self.render_mode) == "ansi":
            return "\n".join(rendering.ansi(self.layout, int(s)) for s in self._state)
        return super().render(mode)
