"""Saving and loading tabular Monte Carlo models, and putting them into another env: `Persistence`, a base of
`TabularMonteCarlo`.

SB3's save and load, with more: the zip is written atomically; it records which algorithm wrote it (`_saved_by`)
and which env it learnt on (`sb3_mc.common.trained_env`), so that `load` refuses another algorithm's file and
warns when a model is put into another env with the same spaces; and it keeps the steps of the running
episodes, so that `load(..., force_reset=False)` goes on where the model stopped.
"""

from __future__ import annotations

import os
import warnings
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any, ClassVar, cast

import gymnasium as gym
import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.save_util import load_from_zip_file
from stable_baselines3.common.type_aliases import GymEnv

from sb3_mc.common.arguments import check_device, check_env_spaces
from sb3_mc.common.atomic import atomic_path
from sb3_mc.common.episode_log import EpisodeLog
from sb3_mc.common.exploring_starts import make_env, starts_only_while_learning
from sb3_mc.common.hyperparameters import HyperparameterError
from sb3_mc.common.observation_check import checked
from sb3_mc.common.trained_env import env_identity, warn_if_other_env

__all__ = ["Persistence"]


def _zip_path(path: Any) -> Path | None:
    """Where SB3's save writes for a path (".zip" added to a name without a suffix); None for a file object or a
    folder (SB3 handles those itself)."""
    if not isinstance(path, (str, os.PathLike)):
        return None
    target = Path(os.fspath(path))
    if target.suffix == "":
        target = Path(f"{target}.zip")
    return None if target.is_dir() else target


def _peek_data(path: Any, custom_objects: dict[str, Any] | None) -> Any:
    """The saved model's data as SB3's load reads it, for a look before `load` (None if the file cannot be read).

    `custom_objects` replace their keys unread, as in SB3's load; an object that cannot be deserialized warns
    only once, in SB3's load itself, not also here.
    """
    try:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="Could not deserialize object", category=UserWarning)
            data, _, _ = load_from_zip_file(path, load_data=True, custom_objects=custom_objects, verbose=0)
    except Exception:  # a missing or damaged file (or bad custom_objects): load() reports it
        return None
    return data


def _saved_by(path: Any, custom_objects: dict[str, Any] | None = None) -> tuple[str | None, str | None]:
    """(the algorithm class a saved model names by its `_saved_by` mark, the policy class of an SB3 model saved by
    another library), each None where it does not apply: unmarked (saved before models were marked), or unreadable
    here (`load` then says what is wrong). A file object is put back where it was; `custom_objects` are SB3's."""
    position = path.tell() if hasattr(path, "seek") and hasattr(path, "tell") else None
    if position is None and not isinstance(path, (str, os.PathLike)):
        return None, None
    try:
        data = _peek_data(path, custom_objects)
    finally:
        if position is not None:
            path.seek(position)
    if not isinstance(data, dict):
        return None, None
    name = data.get("_saved_by")
    policy = data.get("policy_class")
    module = getattr(policy, "__module__", "")
    foreign = (
        f"{module}.{policy.__qualname__}" if isinstance(policy, type) and not module.startswith("sb3_mc") else None
    )
    return (name if isinstance(name, str) else None), foreign


def _a(name: str) -> str:
    """`name` with its article: "a MonteCarloControl", "an OffPolicyMonteCarloControl"."""
    return f"{'an' if name[:1] in 'AEIOU' else 'a'} {name}"


class Persistence(BaseAlgorithm):
    """The part of `TabularMonteCarlo` that saves, loads and changes the env (not used on its own)."""

    log_class: ClassVar[type[EpisodeLog]]
    _log: EpisodeLog | None
    _at_start: np.ndarray | None  # which envs start an episode at the next step, beside the log

    _checked_hyperparameters: Callable[[], None]  # of TabularMonteCarlo

    def _excluded_save_params(self) -> list[str]:
        return [
            *super()._excluded_save_params(),
            "_log",
            "_at_start",
            "_rng",
            "indexer",
            "_block_u",
            "_block_a",
            "_start_watch",
            "_poisoned",
        ]

    def set_env(self, env: GymEnv, force_reset: bool = True) -> None:
        """SB3's set_env; with `force_reset=False` the running episodes go on in the (same) env. An env known to be
        another one than the model learnt on (another layout or env id with the same spaces) gets a warning, as in
        `load`."""
        check_env_spaces(env)
        had = (env_identity(self.env) if self.env is not None else None) or getattr(self, "_env_identity", None)
        super().set_env(checked(env) if isinstance(env, gym.Env) else env, force_reset=force_reset)
        assert self.env is not None  # set just above
        if self.num_timesteps > 0:  # a model that has learnt nothing yet is not another env's
            warn_if_other_env(had, self.env, "the model", into="is set to")
        if force_reset or self._log is None or self._log.n_envs != self.env.num_envs:
            self._log = None

    def save(self, path: Any, exclude: Any = None, include: Any = None) -> None:
        """SB3's save, written atomically, with the env's identity and the steps of the running episodes.

        The zip is written to a temporary file beside `path` and renamed over it, so a save that fails half-way
        (a full disk, Ctrl-C) leaves the previous model whole, and a concurrent `load` never sees a part of one.
        The running episodes let `load(..., force_reset=False)` go on; the identity (the grid's layout, or the
        env id and kwargs) lets `load` warn when the model is put into another env with the same spaces.
        Hyperparameters set since the last `learn` are checked first: a bad one raises before any file is written.
        """
        self._checked_hyperparameters()  # a value set since the last learn that load() would refuse: no file
        keep = self._log is not None and self._last_obs is not None and not self._log.n_pending
        self._running_episodes = cast(EpisodeLog, self._log).running() if keep else None  # keep: there is a log
        self._env_identity = env_identity(self.env) or getattr(self, "_env_identity", None)
        self._saved_by = type(self).__name__  # SB3 builds `cls` in load, so the class is checked from this mark
        try:
            target = _zip_path(path)
            if target is None:
                super().save(path, exclude=exclude, include=include)
            else:
                with atomic_path(target) as temporary:
                    super().save(temporary, exclude=exclude, include=include)
        finally:
            del self._running_episodes

    @classmethod
    def load(cls, path: Any, env: GymEnv | None = None, device: str = "auto", **kwargs: Any) -> Any:  # type: ignore[override]
        """SB3's load (env may also be an env id), with errors that say which file is wrong and why."""
        check_device(device)  # the tables live on the CPU, but a device that does not exist is a mistake
        custom_objects = kwargs.get("custom_objects")
        saved_by, foreign_policy = _saved_by(path, custom_objects)
        if saved_by is not None and saved_by != cls.__name__:
            raise ValueError(f"{path} holds {_a(saved_by)}, not {_a(cls.__name__)}: load it with {saved_by}.load")
        if foreign_policy is not None:
            raise ValueError(
                f"{path} holds a model of another algorithm (its policy is {foreign_policy}), not {_a(cls.__name__)}: "
                "load it with that algorithm's load, e.g. PPO.load or DQN.load"
            )
        if isinstance(env, str):
            env = cls._env_for_load(path, env, custom_objects)
        if isinstance(env, gym.Env):
            env = checked(env)
        try:
            model = super().load(path, env=env, device="cpu", **kwargs)
        except (FileNotFoundError, HyperparameterError):
            raise
        except ValueError as error:
            if "spaces do not match" in str(error):
                raise ValueError(f"cannot load {path} into this env: {error}") from error
            raise ValueError(f"{path} is not a saved {cls.__name__} model: {error}") from error
        except (
            zipfile.BadZipFile,
            KeyError,
            RuntimeError,
            EOFError,
            TypeError,
            AttributeError,
            AssertionError,
        ) as error:
            raise ValueError(
                f"{path} is not a readable {cls.__name__} model ({type(error).__name__}: {error})"
            ) from error
        if not isinstance(model, cls):
            raise ValueError(f"{path} holds {_a(type(model).__name__)}, not {_a(cls.__name__)}")
        if env is not None:
            warn_if_other_env(getattr(model, "_env_identity", None), model.env, path)
        model._resume_running_episodes()
        return model

    def _resume_running_episodes(self) -> None:
        """After `load(..., force_reset=False)`: the saved running episodes go on in the env as it was left."""
        running = self.__dict__.pop("_running_episodes", None)
        if running is None or self._last_obs is None or self.env is None:
            return
        if getattr(self.env.unwrapped, "was_reset", True) is False:
            raise ValueError(
                f"load(..., force_reset=False) goes on with the saved running episodes in the env they ran in, but "
                f"this {type(self.env.unwrapped).__name__} was never reset, so its copies are not where those episodes "
                "were: pass that same env, or load with force_reset=True (the default) to start new episodes"
            )
        if len(running["lengths"]) != self.env.num_envs:
            self._last_obs = None  # another number of envs: start afresh
            return
        self._log = self.log_class.restore(running)
        starts = getattr(self, "_last_episode_starts", None)
        self._at_start = np.ones(self.env.num_envs, dtype=bool) if starts is None else np.asarray(starts, dtype=bool)

    @classmethod
    def _env_for_load(cls, path: Any, env_id: str, custom_objects: dict[str, Any] | None = None) -> Any:
        """Make the env of an id for `load`, with random starts if the saved model used exploring starts."""
        data = _peek_data(path, custom_objects)  # None for an unreadable file, which load() itself reports
        exploring = bool(data and data.get("exploring_starts"))
        return starts_only_while_learning(make_env(env_id, exploring_starts=exploring))
