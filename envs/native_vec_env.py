"""`NativeVecEnv`: what the numpy VecEnvs of this package share, so that each holds only its own game.

A native VecEnv steps all its copies at once in numpy and has no env object per copy. This base class gives
it DummyVecEnv's conventions anyway: `get_attr`, `set_attr` and `env_method` act per copy through
`CopyView`s (with `indices` as None, an int, a list, a range or numpy ints), seeds take effect at the next
`reset()`, `set_options({"start": ...})` places copies at that reset, and finished episodes get Monitor-style
infos while running ones share `RUNNING_INFO`. What it is given is checked before anything changes: the
number of copies against the memory they need, seeds, options and actions (a ValueError naming them).
"""

from __future__ import annotations

import time
from abc import abstractmethod
from collections.abc import Iterable, Sequence
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvObs

from envs.checks import check_positive_integer, check_seed
from envs.copy_view import CopyView
from envs.memory import check_fits
from envs.step_infos import FinishedEpisodes, StepInfos

#: What every copy shares whatever the game: its render mode, its spec and the one generator of the VecEnv.
COMMON_SHARED_NAMES = frozenset({"render_mode", "spec", "np_random", "np_random_seed"})


class NativeVecEnv(VecEnv):
    """Base of the numpy VecEnvs: per-copy attribute access, index handling, seeding, resets and episode infos.

    A subclass sets `view_class` (its `CopyView`), `action_legend` and, before calling `__init__`,
    `world_names` (the attributes of its shared world); it implements the game (`_start_all`, `_place`,
    `_observations`, `step_wait`) and says what its shared attributes are (`_world_value`, `_spec`) and what
    to do instead of setting one per copy (`_fixed_advice`).

    :param n_envs: number of copies
    :param observation_space: the observation space of one copy
    :param action_space: the action space of one copy (`Discrete`)
    :param seed: seed of the one random generator of all copies
    :param render_mode: the render mode of every copy
    """

    view_class: ClassVar[type[CopyView]]
    action_legend: ClassVar[str]
    #: Bytes per copy at the peak of building, seeding, resetting and stepping (the numpy arrays, SB3's per-env
    #: lists of dicts, seed()'s list, a step's temporaries and infos), checked against memory before any is made.
    bytes_per_copy: ClassVar[int]
    world_names: frozenset[str] = frozenset()

    def __init__(
        self,
        n_envs: int,
        observation_space: spaces.Space,
        action_space: spaces.Discrete,
        seed: int | None = None,
        render_mode: str | None = None,
    ) -> None:
        n_envs = self.check_n_envs(n_envs)
        seed = check_seed(seed)
        self.render_mode = render_mode
        self.shared_names = COMMON_SHARED_NAMES | self.world_names
        self._views: dict[int, CopyView] = {}
        self._rng = np.random.default_rng(seed)
        self._rng_seed = seed
        self._pending_seed: int | None = None
        self._n_actions = int(action_space.n)
        self._t_start = time.time()
        #: False until the first `reset`: only then are the copies where an observation of them says
        self.was_reset = False
        super().__init__(n_envs, observation_space, action_space)

    @classmethod
    def check_n_envs(cls, n_envs: Any) -> int:
        """`n_envs` as an int if it is a positive integer whose copies fit in memory, else a ValueError naming it."""
        n_envs = check_positive_integer(n_envs, "n_envs")
        check_fits(
            f"n_envs={n_envs:,}: the arrays of {n_envs:,} copies of {cls.__name__} ({cls.bytes_per_copy} bytes a copy)",
            n_envs * cls.bytes_per_copy,
            cls.bytes_per_copy,
            "copies (n_envs) on this machine",
        )
        return n_envs

    # ------------------------------------------------------------------------------- the game, per subclass
    @abstractmethod
    def _start_all(self) -> None:
        """Start a new episode in every copy (the VecEnv's own start rule)."""

    @abstractmethod
    def _check_start(self, start: Any) -> Any:
        """`start` as a valid start state of a copy, or a ValueError naming it and saying which are allowed."""

    @abstractmethod
    def _place(self, index: int, start: Any) -> None:
        """Put copy `index` in the state `start` now (ValueError naming it if it is not a valid start)."""

    @abstractmethod
    def _observations(self) -> VecEnvObs:
        """The observations of all copies, as `reset()` and `step()` return them."""

    @abstractmethod
    def _world_value(self, name: str) -> Any:
        """The value of `name`, one of `world_names`: the same for every copy."""

    @abstractmethod
    def _spec(self) -> gym.envs.registration.EnvSpec | None:
        """The spec of a scalar env that plays as one copy does, or None if no registered env does."""

    @abstractmethod
    def _fixed_advice(self, name: str) -> str:
        """Why the shared attribute `name` cannot be set per copy, and what to do instead."""

    def _missing_hint(self, name: str) -> str:
        """More to say when a copy has no attribute `name` (empty: nothing)."""
        return ""

    # ---------------------------------------------------------------------------- placing copies, at once
    def placeable_starts(self) -> np.ndarray | None:
        """The observations a copy can be put in by `place` (a 1-D array), or None if this VecEnv cannot place them."""
        return None

    def place(self, indices: np.ndarray, starts: np.ndarray) -> VecEnvObs:
        """Put the copies `indices` in the states `starts` now (each one of `placeable_starts`); all observations.

        For a learner that chooses where its next episodes start: call it between steps, on copies whose episode
        has just begun. Every start is checked before any copy moves (a ValueError naming the first bad one).
        """
        indices = np.asarray(indices, dtype=np.int64).reshape(-1)
        starts = np.asarray(starts).reshape(-1)
        if indices.size != starts.size:
            raise ValueError(f"place: {indices.size} copies but {starts.size} starts")
        checked = [self._check_start(start) for start in starts.tolist()]
        for i, start in zip(self._indices(indices.tolist()), checked, strict=True):
            self._place(i, start)
        return self._observations()

    # ---------------------------------------------------------------------------------- seeding and reset
    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Reseed the generator at the next `reset()` (as SB3's VecEnvs do); returns the seeds SB3 would give.

        `seed` is None (a random seed) or a non-negative integer; anything else is refused before anything changes.
        """
        seed = check_seed(seed)
        if seed is None:
            seed = int(np.random.randint(0, np.iinfo(np.uint32).max, dtype=np.uint32))
        self._pending_seed = seed
        return [self._pending_seed + i for i in range(self.num_envs)]

    def set_options(self, options: list[dict] | dict | None = None) -> None:
        """Options of the next `reset()`, as SB3's `set_options`: one dict for all copies or a list of one per copy.

        The only option is "start" (a valid start state); anything else is refused now, before it is kept.
        """
        if options is not None and not isinstance(options, dict):
            if isinstance(options, (str, bytes)) or not isinstance(options, Sequence):
                raise ValueError(f"options must be None, a dict or a list of {self.num_envs} dicts, got {options!r}")
            if len(options) != self.num_envs:
                raise ValueError(f"options must be a list of one dict per copy ({self.num_envs}), got {len(options)}")
        for item in [options] if options is None or isinstance(options, dict) else options:
            self._start_option(item)
        super().set_options(options)

    def _start_option(self, options: Any) -> Any:
        """The checked "start" of one copy's options (None: none); other keys and non-dicts are refused."""
        if options is None or (isinstance(options, dict) and not options):
            return None
        if not isinstance(options, dict) or set(options) - {"start"}:
            raise ValueError(
                f"options of a copy must be a dict whose only key is 'start' (a start state), got {options!r}"
            )
        start = options.get("start")
        return None if start is None else self._check_start(start)

    def reset(self) -> VecEnvObs:
        """New episodes in all copies; a pending `seed()` first, then the `set_options({"start": ...})` given.

        The starts are checked before any copy changes.
        """
        starts = [(i, self._start_option(options)) for i, options in enumerate(self._options) if options]
        if self._pending_seed is not None:
            self._rng = np.random.default_rng(self._pending_seed)
            self._rng_seed, self._pending_seed = self._pending_seed, None
        self._start_all()
        for i, start in starts:
            if start is not None:
                self._place(i, start)
        self._reset_options()
        self._reset_seeds()
        self.reset_infos = [{} for _ in range(self.num_envs)]
        self.was_reset = True
        return self._observations()

    # ------------------------------------------------------------------------------------------- stepping
    def step_async(self, actions: np.ndarray) -> None:
        """Check the actions and keep them for `step_wait`: one integer per copy, shape (n,) or (n, 1).

        Integer dtypes only, as the scalar envs take only integers: bools, floats (even 1.0) and strings are
        refused, as is anything out of range, before the VecEnv changes.
        """
        n = self.num_envs
        try:
            given = np.asarray(actions)
        except (TypeError, ValueError, OverflowError):
            given = np.asarray(None)
        if given.dtype.kind not in "iu" or given.shape not in ((n,), (n, 1)):
            raise ValueError(self._actions_message(f"{given.dtype} array of shape {given.shape}: {actions!r}"))
        flat = given.reshape(n).astype(np.int64, copy=False)
        if (flat.view(np.uint64) >= self._n_actions).any():  # negatives (and uint64s beyond int64) wrap round
            bad = given.reshape(n)[(flat < 0) | (flat >= self._n_actions)][:5]
            raise ValueError(self._actions_message(f"out of range: {bad.tolist()}"))
        self._actions = flat

    def _actions_message(self, got: str) -> str:
        n, k = self.num_envs, self._n_actions
        if len(got) > 300:
            got = got[:300] + "..."
        return (
            f"actions must be {n} integers in 0..{k - 1} ({self.action_legend}), of shape ({n},) or ({n}, 1) and "
            f"an integer dtype (numpy integers are fine; bools, floats and strings are not), got {got}"
        )

    def _step_infos(
        self,
        finished: np.ndarray,
        last_observations: np.ndarray | tuple[np.ndarray, ...],
        truncated: np.ndarray | None,
        returns: np.ndarray,
        lengths: np.ndarray,
    ) -> StepInfos:
        """The infos of a step in which the copies `finished` ended (the other arrays: one entry per finished copy).

        DummyVecEnv's and Monitor's dicts, built when the list is first read (see `envs.step_infos`).
        """
        if not finished.size:
            return StepInfos(self.num_envs, None)
        episodes = FinishedEpisodes(
            envs=finished,
            last_observations=last_observations,
            truncated=np.zeros(finished.size, dtype=bool) if truncated is None else truncated,
            returns=returns,
            lengths=lengths,
            seconds=round(time.time() - self._t_start, 6),
        )
        return StepInfos(self.num_envs, episodes)

    # ------------------------------------------------------------------------------- per-copy attributes
    def shared_value(self, name: str) -> Any:
        """The value of the shared attribute `name` (one of `shared_names`), the same for every copy."""
        if name == "render_mode":
            return self.render_mode
        if name == "spec":
            return self._spec()
        if name == "np_random":
            return self._rng
        if name == "np_random_seed":
            return -1 if self._rng_seed is None else int(self._rng_seed)  # -1: unknown, as Gymnasium says
        return self._world_value(name)

    def fixed_message(self, name: str, is_method: bool = False) -> str:
        """The error message of setting `name` on a copy, which cannot be done."""
        kind = type(self).__name__
        if is_method:
            advice = f"it is a method of every copy ({self.view_class.__name__}.{name}), not replaced per copy"
        elif name in ("np_random", "np_random_seed"):
            advice = (
                "all copies draw from one generator; reseed it with seed(n) (used at the next reset()) or build "
                f"the {kind} with seed=n"
            )
        else:
            advice = self._fixed_advice(name)
        return f"{kind}: {name!r} cannot be set per copy: {advice}"

    def missing_message(self, name: str, index: int) -> str:
        """The error message of reading `name` from copy `index`, which has no such attribute."""
        return f"copy {index} of {type(self).__name__} has no attribute {name!r}{self._missing_hint(name)}"

    def _view(self, index: int) -> CopyView:
        """The view of copy `index`, made on first use and kept (with what was set on it)."""
        view = self._views.get(index)
        if view is None:
            view = self._views[index] = self.view_class(self, index)
        return view

    def _indices(self, indices: VecEnvIndices) -> list[int]:
        """`indices` as a list of copy numbers: None is all; an int, a list, a range or numpy ints; -1 is the last."""
        n = self.num_envs
        if indices is None:
            return list(range(n))
        items: Iterable[Any] = indices if isinstance(indices, Iterable) else [indices]
        result = []
        for i in items:
            if isinstance(i, (bool, np.bool_)) or not isinstance(i, (int, np.integer)):
                raise TypeError(f"env indices must be integers, got {i!r} (for a mask of envs: np.flatnonzero(mask))")
            if not -n <= i < n:
                raise IndexError(f"env index {i} is out of range for {n} envs")
            result.append(int(i) % n)
        return result

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """Each copy's `attr_name`, as DummyVecEnv's `get_attr` (the copy's `get_wrapper_attr`).

        A shared attribute is looked up once and given for every copy.
        """
        idx = self._indices(indices)
        if attr_name in self.shared_names:
            value = self.shared_value(attr_name)
            return [value for _ in idx]
        return [self._view(i).get_wrapper_attr(attr_name) for i in idx]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set `attr_name` on each copy, as DummyVecEnv's `set_attr`: the per-copy state, or a new attribute.

        A shared attribute (or a method) is refused with an AttributeError that names it and says what to do.
        """
        for i in self._indices(indices):
            setattr(self._view(i), attr_name, value)

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs: Any
    ) -> list[Any]:
        """Call `method_name` of each copy's view, as DummyVecEnv's `env_method` calls each env's.

        `reset` and `step` are refused (AttributeError): they belong to the VecEnv, which steps all copies at once.
        """
        return [
            self._view(i).get_wrapper_attr(method_name)(*method_args, **method_kwargs) for i in self._indices(indices)
        ]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        """True only for SB3's Monitor: the copies report Monitor's `info["episode"]` themselves.

        That is what `evaluate_policy` and `EvalCallback` check before trusting episode returns.
        """
        from stable_baselines3.common.monitor import Monitor

        wrapped = (
            isinstance(wrapper_class, type) and issubclass(Monitor, wrapper_class) and wrapper_class is not gym.Wrapper
        )
        return [wrapped for _ in self._indices(indices)]

    def close(self) -> None:
        return None
