"""`GridWorldVecEnv`: many copies of the grid world stepped at once in numpy, as an SB3 VecEnv."""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvStepReturn

from envs import rendering
from envs.grid_world import GridWorldEnv


class _RunningInfo(dict):
    """The info of an env that did not finish this step: `{"TimeLimit.truncated": False}`, shared, read-only.

    Building thousands of fresh dicts per step would cost more than the whole numpy step, so every env
    that is still running gets this one object. Copies (`dict(info)`, `info.copy()`, `deepcopy`) are
    ordinary dicts; writing into it raises a TypeError instead of leaking into other envs.
    """

    def _read_only(self, *args: Any, **kwargs: Any) -> None:
        raise TypeError(
            "GridWorldVecEnv shares one read-only info dict between the envs that did not finish this step; "
            "copy it first (dict(info)) to modify it"
        )

    __setitem__ = __delitem__ = __ior__ = update = setdefault = pop = popitem = clear = _read_only  # type: ignore[assignment]

    def __copy__(self) -> dict:
        return dict(self)

    def __deepcopy__(self, memo: dict) -> dict:
        return dict(self)

    def __reduce__(self) -> tuple:
        return (dict, (dict(self),))


RUNNING_INFO = _RunningInfo({"TimeLimit.truncated": False})


class GridWorldVecEnv(VecEnv):
    """`n_envs` grid worlds stepped together, with DummyVecEnv's conventions.

    Finished envs reset at once (with exploring starts, if enabled) and report
    `info["terminal_observation"]`, `info["TimeLimit.truncated"]` and a Monitor-style
    `info["episode"] = {"r": return, "l": length, "t": seconds since creation}`, so SB3's episode
    statistics work without a VecMonitor.

    :param n_envs: number of copies
    :param seed: seed of the random generator (the same seed gives the same trajectories)
    :param max_episode_steps: time limit per episode (1000, as the registered envs), None for no limit
    :param render_mode: None or "rgb_array" (a tiled image of all copies) or "ansi"
    :param world_kwargs: the world's layout, exactly as `GridWorldEnv` takes it (rows, cols, obstacles,
        terminals, step_reward, transition, start, exploring_starts)
    """

    def __init__(
        self,
        n_envs: int = 1,
        seed: int | None = None,
        max_episode_steps: int | None = 1000,
        render_mode: str | None = None,
        **world_kwargs: Any,
    ) -> None:
        if isinstance(n_envs, bool) or not isinstance(n_envs, (int, np.integer)) or n_envs < 1:
            raise ValueError(f"n_envs must be a positive integer, got {n_envs!r}")
        if max_episode_steps is not None and (
            not isinstance(max_episode_steps, (int, np.integer)) or max_episode_steps < 1
        ):
            raise ValueError(f"max_episode_steps must be a positive integer or None, got {max_episode_steps!r}")
        if render_mode not in (None, "rgb_array", "ansi"):
            raise ValueError(f"render_mode must be None, 'rgb_array' or 'ansi', got {render_mode!r}")
        self._proto = GridWorldEnv(render_mode=render_mode, **world_kwargs)
        self.layout = self._proto.layout
        self.exploring_starts = self._proto.exploring_starts
        self.max_episode_steps = None if max_episode_steps is None else int(max_episode_steps)
        self.render_mode = render_mode
        super().__init__(int(n_envs), self._proto.observation_space, self._proto.action_space)
        self.metadata = {"render_modes": [render_mode] if render_mode else [], "render_fps": 4}
        self._rng = np.random.default_rng(seed)
        self._pending_seed: int | None = None
        n = self.num_envs
        self._state = np.full(n, self.layout.start_state, dtype=np.int64)
        self._ep_return = np.zeros(n)
        self._ep_length = np.zeros(n, dtype=np.int64)
        self._actions = np.zeros(n, dtype=np.int64)
        self._t_start = time.time()
        self._move = self.layout.move.ravel()
        self._keep = self.layout.alias_keep.ravel()
        self._alias = self.layout.alias_to.ravel()
        self._reward_of = self.layout.reward_of.astype(np.float32)
        self._reward64 = self.layout.reward_of
        self._is_terminal = self.layout.is_terminal

    # ------------------------------------------------------------------------------------ the model
    @property
    def P(self) -> dict:
        """The toy-text model `P[s][a]`, as on the scalar env."""
        return self._proto.P

    # -------------------------------------------------------------------------------------- stepping
    def _starts(self, count: int) -> np.ndarray:
        if self.exploring_starts:
            return self.layout.start_states[self._rng.integers(0, self.layout.start_states.size, size=count)]
        return np.full(count, self.layout.start_state, dtype=np.int64)

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Reseed the generator at the next `reset()` (as SB3's VecEnvs do)."""
        if seed is None:
            seed = int(np.random.randint(0, np.iinfo(np.uint32).max, dtype=np.uint32))
        self._pending_seed = int(seed)
        return [self._pending_seed + i for i in range(self.num_envs)]

    def reset(self) -> np.ndarray:
        if self._pending_seed is not None:
            self._rng = np.random.default_rng(self._pending_seed)
            self._pending_seed = None
        self._state[:] = self._starts(self.num_envs)
        for i, options in enumerate(self._options):
            if options and options.get("start") is not None:
                self._state[i] = self.layout.check_start_state(options["start"])
        self._reset_options()
        self._reset_seeds()
        self._ep_return[:] = 0.0
        self._ep_length[:] = 0
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return self._state.copy()

    def step_async(self, actions: np.ndarray) -> None:
        actions = np.asarray(actions)
        if actions.shape not in ((self.num_envs,), (self.num_envs, 1)):
            raise ValueError(f"expected {self.num_envs} actions (shape ({self.num_envs},)), got shape {actions.shape}")
        actions = actions.reshape(self.num_envs)
        if actions.dtype.kind not in "iub" and not np.all(actions == np.floor(actions)):
            raise ValueError("actions must be integers 0 UP, 1 RIGHT, 2 DOWN, 3 LEFT")
        actions = actions.astype(np.int64, copy=False)
        if actions.min() < 0 or actions.max() > 3:
            raise ValueError(
                f"actions must be in 0..3 (UP, RIGHT, DOWN, LEFT), got {actions[(actions < 0) | (actions > 3)][:5]}"
            )
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        u = self._rng.random(self.num_envs) * 4.0
        k = u.astype(np.intp)
        flat = self._actions * 4 + k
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
            truncated = (self._ep_length >= self.max_episode_steps) & ~terminated
            dones = terminated | truncated
        infos: list[dict[str, Any]] = [RUNNING_INFO] * self.num_envs
        finished = np.flatnonzero(dones)
        if finished.size:
            t = round(time.time() - self._t_start, 6)
            cut = truncated[finished].tolist() if truncated is not None else [False] * finished.size
            for i, last, was_cut, ret, length in zip(
                finished.tolist(),
                state[finished].tolist(),
                cut,
                self._ep_return[finished].tolist(),
                self._ep_length[finished].tolist(),
                strict=True,
            ):
                infos[i] = {
                    "TimeLimit.truncated": was_cut,
                    "terminal_observation": last,
                    "episode": {"r": round(ret, 6), "l": length, "t": t},
                }
            state[finished] = self._starts(finished.size)
            self._ep_return[finished] = 0.0
            self._ep_length[finished] = 0
        self._state = state
        return state.copy(), rewards, dones, infos

    # ---------------------------------------------------------------------------- VecEnv plumbing
    def close(self) -> None:
        return None

    def _indices(self, indices: VecEnvIndices) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        if isinstance(indices, (int, np.integer)):
            return [int(indices)]
        return list(indices)

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """Attributes of the world (the same for every copy); `s` is each copy's current state."""
        idx = self._indices(indices)
        if attr_name == "s":
            return [int(self._state[i]) for i in idx]
        value = getattr(self._proto, attr_name)
        return [value for _ in idx]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        if attr_name == "s":
            for i in self._indices(indices):
                self._state[i] = self.layout.check_start_state(value)
            return
        raise AttributeError(
            f"GridWorldVecEnv copies share one world; set_attr({attr_name!r}) is not supported (only 's')"
        )

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs: Any
    ) -> list[Any]:
        if method_name in ("reset", "step"):
            raise AttributeError(f"call {method_name}() on the GridWorldVecEnv itself, not through env_method")
        method = getattr(self._proto, method_name)
        return [method(*method_args, **method_kwargs) for _ in self._indices(indices)]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        """True only for SB3's Monitor: the copies report Monitor's `info["episode"]` themselves.

        That is what `evaluate_policy` and `EvalCallback` check before trusting episode returns.
        """
        from stable_baselines3.common.monitor import Monitor

        wrapped = (
            isinstance(wrapper_class, type) and issubclass(Monitor, wrapper_class) and wrapper_class is not gym.Wrapper
        )
        return [wrapped for _ in self._indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [rendering.rgb(self.layout, int(s)) for s in self._state]

    def render(self, mode: str | None = None) -> np.ndarray | str | None:
        if (mode or self.render_mode) == "ansi":
            return "\n".join(rendering.ansi(self.layout, int(s)) for s in self._state)
        return super().render(mode)
