"""`TabularMonteCarlo`: the SB3 learn loop shared by Monte Carlo control and prediction.

It steps the VecEnv, keeps the steps of running episodes in an `EpisodeLog`, and hands every batch of
finished episodes to the subclass's `_train`. Callbacks, logging, progress bar, exact step counts and
episodes that continue across `learn` calls follow SB3's conventions.
"""

from __future__ import annotations

import inspect
import os
import sys
import time
import zipfile
from pathlib import Path
from typing import Any, ClassVar, TypeVar

import gymnasium as gym
import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.save_util import load_from_zip_file
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback
from stable_baselines3.common.utils import safe_mean
from stable_baselines3.common.vec_env import VecEnv

from sb3_mc.common.atomic import atomic_path
from sb3_mc.common.averaging import RecencyClock
from sb3_mc.common.env_identity import env_identity, warn_if_other_env
from sb3_mc.common.env_ids import qualified_id
from sb3_mc.common.episode_log import EpisodeBatch, EpisodeLog
from sb3_mc.common.exploring_starts import (
    make_env,
    random_starts_while_learning,
    starts_only_while_learning,
)
from sb3_mc.common.hyperparameters import (
    HyperparameterError,
    check_common_hyperparameters,
    check_flag,
    check_integer,
    check_max_episode_steps,
    check_path_or_none,
    check_seed,
    check_verbose,
)
from sb3_mc.common.interrupts import InterruptGuard, deferred_interrupts, shielded
from sb3_mc.common.observation_check import checked
from sb3_mc.common.start_check import StartWatch, env_randomizes_starts, fixed_start_message
from sb3_mc.common.tabular_spaces import StateIndexer, check_tabular_spaces, copy_observations, set_observation
from sb3_mc.common.time_limits import episode_cut
from sb3_mc.common.user_warnings import warn

SelfTabular = TypeVar("SelfTabular", bound="TabularMonteCarlo")

# Learning waits for this many finished episodes (episodes_per_update=None), or for this many of their steps,
# whichever comes first: short episodes are learnt from in batches, a long one (the looping policies early in
# training) at once, so that the policy acting next has learnt from it.
DEFAULT_EPISODES_PER_UPDATE = 16
STEPS_PER_UPDATE = 1024


# With more envs than this, episodes_per_update=None waits for a quarter of the envs' episodes (at most
# MAX_EPISODES_PER_UPDATE) or a quarter of an episode's length instead.
MANY_ENVS = 4 * DEFAULT_EPISODES_PER_UPDATE
MAX_EPISODES_PER_UPDATE = 64
WAIT_FRACTION = 0.25


def update_rule(episodes_per_update: int | None, n_envs: int) -> tuple[int, int | None, float | None]:
    """When learning happens: (episodes, steps, wait), whichever comes first; None: no such limit.

    An explicit episodes_per_update: that many episodes. None, up to 64 envs: 16 episodes or 1024 steps. None,
    with more envs: a quarter of the envs' episodes (at most 64), or once the episodes that ended first have
    waited a quarter of their length (in vectorized steps). n envs running episodes of L steps finish about
    n / L of them per step, so either is a wait of at most about L / 4 steps whatever L is, and each update's
    fixed cost is shared by more episodes; the wait limit starts learning at once when only a few episodes end
    while the others loop. On a 100x100 grid with 256 envs the 1024-step limit meant an update every 4 steps
    (about 5 episodes): waiting for 64 gave 1.9x the env steps per second and the same learning per step; with
    1024 envs, waiting for 256 learnt less per step than 64 (bench/bench_scale.py).
    """
    if episodes_per_update is not None:
        return episodes_per_update, None, None
    if n_envs <= MANY_ENVS:
        return DEFAULT_EPISODES_PER_UPDATE, STEPS_PER_UPDATE, None
    return min(int(n_envs * WAIT_FRACTION), MAX_EPISODES_PER_UPDATE), None, WAIT_FRACTION


def _zip_path(path: Any) -> Path | None:
    """Where SB3's save writes for a path (".zip" added to a name without a suffix); None for a file object or a
    folder (SB3 handles those itself)."""
    if not isinstance(path, (str, os.PathLike)):
        return None
    target = Path(os.fspath(path))
    if target.suffix == "":
        target = Path(f"{target}.zip")
    return None if target.is_dir() else target


def check_construction_arguments(
    algorithm: type,
    policy: Any,
    env: Any,
    policy_kwargs: Any,
    stats_window_size: Any,
    tensorboard_log: Any,
    verbose: Any,
    seed: Any,
    device: Any,
) -> None:
    """Check what SB3's BaseAlgorithm takes before it sees it (it would raise TypeErrors, or accept nonsense)."""
    aliases = getattr(algorithm, "policy_aliases", {})
    if isinstance(policy, str):
        if aliases and policy not in aliases:
            raise HyperparameterError(f"policy {policy!r} is unknown; {algorithm.__name__} takes {sorted(aliases)}")
    elif not (isinstance(policy, type) and issubclass(policy, BasePolicy)):
        names = ", ".join(repr(name) for name in aliases) or "a policy class"
        raise HyperparameterError(f"policy must be {names} or its class, got {policy!r}")
    if not (env is None or isinstance(env, (str, gym.Env, VecEnv))):
        raise HyperparameterError(
            f"env must be a Gymnasium env, an env id or an SB3 VecEnv, got {type(env).__name__} {env!r}"
        )
    if policy_kwargs is not None and not isinstance(policy_kwargs, dict):
        raise HyperparameterError(f"policy_kwargs must be None or a dict, got {policy_kwargs!r}")
    if policy_kwargs and "epsilon" in policy_kwargs and algorithm._offers_epsilon():
        name = algorithm.__name__
        raise HyperparameterError(
            f"policy_kwargs epsilon would be overridden by {name}'s own epsilon, which both learning and "
            f"predict(deterministic=False) use: pass {name}(..., epsilon={policy_kwargs['epsilon']!r}) instead"
        )
    check_integer("stats_window_size", stats_window_size, low=1)
    check_path_or_none("tensorboard_log", tensorboard_log)
    check_verbose(verbose)
    check_seed(seed)
    check_device(device)


def check_device(device: Any) -> None:
    """A device torch knows ("auto" too); the tables live on the CPU whatever it is (a warning says so)."""
    if isinstance(device, str) and device == "auto":
        return
    try:
        th.device(device)
    except (RuntimeError, TypeError, ValueError):
        raise HyperparameterError(f"device must be 'cpu', 'auto' or another torch device, got {device!r}") from None


def _check_env_spaces(env: Any) -> None:
    if env is None or isinstance(env, str):
        return
    check_tabular_spaces(env.observation_space, env.action_space)


def _saved_by(path: Any) -> tuple[str | None, str | None]:
    """(the algorithm class a saved model names by its `_saved_by` mark, the policy class of an SB3 model saved by
    another library), each None where it does not apply: unmarked (saved before models were marked), or unreadable
    here (`load` then says what is wrong). A file object is put back where it was."""
    position = path.tell() if hasattr(path, "seek") and hasattr(path, "tell") else None
    if position is None and not isinstance(path, (str, os.PathLike)):
        return None, None
    try:
        data, _, _ = load_from_zip_file(path, load_data=True, verbose=0)
    except Exception:  # a missing or damaged file: load() reports it
        return None, None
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


def algorithm_stream(seed: int) -> np.random.SeedSequence:
    """The algorithm's own random stream for `seed`: apart from `default_rng(seed)`, which the native VecEnvs
    (and any env seeded alike) use, so that exploration is never the env's own noise drawn a second time."""
    return np.random.SeedSequence(seed, spawn_key=(0,))


def policy_stream(seed: int) -> np.random.SeedSequence:
    """The policy's stream for `seed` (its stochastic `predict`), apart from the env's and the algorithm's."""
    return np.random.SeedSequence(seed, spawn_key=(1,))


def global_seed() -> int:
    """A seed drawn from NumPy's global generator (what SB3's global `set_random_seed` seeds)."""
    return int(np.random.randint(0, 2**31 - 1))


def logger_is_read(logger: Logger) -> bool:
    """Whether anything sees what is recorded: an output format, or a Logger subclass with its own record or dump.

    SB3's algorithms record whatever the logger; a plain Logger without output formats would only throw the
    values away at its next dump, so the dumps (about 30 us each, up to one per step with 1024 envs) are skipped.
    """
    cls = type(logger)
    return bool(logger.output_formats) or cls.record is not Logger.record or cls.dump is not Logger.dump


class TabularMonteCarlo(BaseAlgorithm):
    """Base of the tabular Monte Carlo algorithms (not used directly).

    Subclasses implement `_select_actions(states, at_start)` (0-based action indices) and
    `_train(batch, truncated)`, which learns from a batch of finished episodes. An env id is made here,
    with random start states when `exploring_starts` is set.
    """

    #: The log that keeps running episodes' steps; a subclass that needs more per step (the behaviour
    #: probabilities of off-policy control) names its own `EpisodeLog` subclass here.
    log_class: ClassVar[type[EpisodeLog]] = EpisodeLog

    def __init__(
        self,
        policy: str | type,
        env: GymEnv | str | None,
        gamma: float = 1.0,
        first_visit: bool = True,
        learn_from_truncated: bool = True,
        max_episode_steps: int | str | None = "auto",
        episodes_per_update: int | None = None,
        exploring_starts: bool = False,
        nonfinite_rewards: str = "raise",
        policy_kwargs: dict[str, Any] | None = None,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: str = "cpu",
        _init_setup_model: bool = True,
    ) -> None:
        self.gamma = gamma
        self.first_visit = first_visit
        self.learn_from_truncated = learn_from_truncated
        self.max_episode_steps = max_episode_steps
        self.episodes_per_update = episodes_per_update
        self.nonfinite_rewards = nonfinite_rewards
        self._check_hyperparameters()
        check_construction_arguments(
            type(self), policy, env, policy_kwargs, stats_window_size, tensorboard_log, verbose, seed, device
        )
        seed = check_seed(seed)  # a Python int: SB3 seeds Python's `random` with it
        if str(device) not in ("cpu", "auto"):
            warn(f"tabular tables live on the CPU; device={device!r} is ignored")
        if env is None and _init_setup_model:
            raise ValueError(
                "env=None is only for loading (with _init_setup_model=False, as load() does): pass an env, an env "
                "id or a VecEnv"
            )
        if isinstance(env, str):
            env = make_env(qualified_id(env), exploring_starts=exploring_starts)
            env = starts_only_while_learning(env)
        _check_env_spaces(env)
        if isinstance(env, gym.Env):
            env = checked(env)
        super().__init__(
            policy=policy,
            env=env,
            learning_rate=0.0,
            policy_kwargs=policy_kwargs,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            verbose=verbose,
            device="cpu",
            support_multi_env=True,
            seed=seed,
            supported_action_spaces=(spaces.Discrete,),
        )
        if getattr(self, "observation_space", None) is not None:
            check_tabular_spaces(self.observation_space, self.action_space)
        self._n_updates = 0
        self._episodes_seen = 0
        self._clock: RecencyClock | None = None
        self._last_update_changes = 0
        self._log: EpisodeLog | None = None
        self._at_start: np.ndarray | None = None
        self._long_episode_warned = False
        self._episode_cut: int | None = None
        self._can_reset_envs = True
        self._nonfinite_warned = False
        self._poisoned: np.ndarray | None = None
        self._start_watch: StartWatch | None = None
        self._starts_checked = False

    @classmethod
    def _offers_epsilon(cls) -> bool:
        """Whether the algorithm takes an `epsilon` (exploration at every step), for the warnings' advice."""
        return "epsilon" in inspect.signature(cls).parameters

    # ------------------------------------------------------------------------------------- set-up
    def _check_hyperparameters(self) -> None:
        """Check the hyperparameters as they are now and normalise them (subclasses add theirs).

        Called at construction, by `_setup_model` (after `load` has applied `custom_objects` and keyword
        arguments) and at the start of every `learn`, so that a value changed in between is checked and used.
        """
        check_common_hyperparameters(self.gamma, self.first_visit, self.max_episode_steps, self.episodes_per_update)
        self.gamma = float(self.gamma)
        self.first_visit = bool(self.first_visit)
        self.learn_from_truncated = check_flag("learn_from_truncated", self.learn_from_truncated)
        self.max_episode_steps = check_max_episode_steps(self.max_episode_steps)
        self.episodes_per_update = check_integer("episodes_per_update", self.episodes_per_update, none_ok=True)
        if self.nonfinite_rewards not in ("raise", "skip"):
            raise HyperparameterError(
                f"nonfinite_rewards must be 'raise' (refuse a NaN or infinite reward) or 'skip' (do not learn from "
                f"its episode), got {self.nonfinite_rewards!r}"
            )

    def _setup_common(self) -> None:
        """What every subclass's `_setup_model` needs: the state indexer and a random generator."""
        self._check_hyperparameters()
        self.indexer = StateIndexer(self.observation_space)
        self.n_states = self.indexer.n_states
        self.n_actions = int(self.action_space.n)
        self._action_start = int(self.action_space.start)
        self._log = None
        self._at_start = None
        self._truncation_key = "TimeLimit.truncated"
        if getattr(self, "_clock", None) is None:
            self._clock = RecencyClock(self.recency_in_use)
        self._clock.recency = self.recency_in_use
        self.set_random_seed(self.seed)

    @property
    def recency_in_use(self) -> int:
        """The exponent of the recency weights: the algorithm's `recency` (0 if it has none)."""
        return int(getattr(self, "recency", 0))

    def set_random_seed(self, seed: int | None = None) -> None:
        """SB3's set_random_seed, which also reseeds this algorithm's generator and its policy's.

        Without a seed the generators are drawn from NumPy's global one, so that SB3's global
        `stable_baselines3.common.utils.set_random_seed(n)` makes a run reproducible, as it does for DQN.
        """
        super().set_random_seed(seed)
        seed = seed if seed is not None else global_seed()
        self._rng = np.random.default_rng(algorithm_stream(seed))
        policy = getattr(self, "policy", None)
        if hasattr(policy, "seed"):
            policy.seed(policy_stream(seed))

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
        _check_env_spaces(env)
        had = (env_identity(self.env) if self.env is not None else None) or getattr(self, "_env_identity", None)
        super().set_env(checked(env) if isinstance(env, gym.Env) else env, force_reset=force_reset)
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
        self._check_hyperparameters()  # a value set since the last learn that load() would refuse: no file
        keep = self._log is not None and self._last_obs is not None and not self._log.n_pending
        self._running_episodes = self._log.running() if keep else None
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
        saved_by, foreign_policy = _saved_by(path)
        if saved_by is not None and saved_by != cls.__name__:
            raise ValueError(f"{path} holds {_a(saved_by)}, not {_a(cls.__name__)}: load it with {saved_by}.load")
        if foreign_policy is not None:
            raise ValueError(
                f"{path} holds a model of another algorithm (its policy is {foreign_policy}), not {_a(cls.__name__)}: "
                "load it with that algorithm's load, e.g. PPO.load or DQN.load"
            )
        if isinstance(env, str):
            env = cls._env_for_load(path, env)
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
    def _env_for_load(cls, path: Any, env_id: str) -> Any:
        """Make the env of an id for `load`, with random starts if the saved model used exploring starts."""
        try:
            data, _, _ = load_from_zip_file(path, load_data=True)
        except Exception:  # an unreadable file is reported by load() itself
            data = None
        exploring = bool(data and data.get("exploring_starts"))
        return starts_only_while_learning(make_env(env_id, exploring_starts=exploring))

    def predict(
        self,
        observation: Any,
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """SB3's predict; `deterministic=False` explores as the hyperparameters say now (`model.epsilon = ...`)."""
        if not deterministic:
            self._sync_exploration()
        return super().predict(observation, state, episode_start, deterministic)

    def _sync_exploration(self) -> None:
        """Give the policy the exploration rate of the hyperparameters as they are now (algorithms with one)."""

    # ------------------------------------------------------------------------------------ learning
    def _select_actions(self, states: np.ndarray, at_start: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def _train(self, batch: EpisodeBatch) -> None:
        raise NotImplementedError

    def _on_learn_start(self) -> None:
        """Hook run once per `learn` call, after the env is ready."""

    def _check_starts(self) -> None:
        """With exploring starts, warn once if the env does not randomise its starts (said, or seen in play)."""
        if not getattr(self, "exploring_starts", False) or self._starts_checked:
            return
        says = env_randomizes_starts(self.env)
        if says is None:
            if self._start_watch is None:
                self._start_watch = StartWatch(type(self).__name__, control=self._offers_epsilon())
            return
        self._starts_checked = True
        if says is False:
            warn(
                fixed_start_message(
                    type(self).__name__, "this env always starts in the same state", self._offers_epsilon()
                ),
            )

    def learn(
        self: SelfTabular,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int | None = 100,
        tb_log_name: str | None = None,
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfTabular:
        """Train for `total_timesteps` env steps (the first multiple of n_envs at or past it).

        :param total_timesteps: env steps to take (summed over the envs)
        :param callback: SB3 callback(s): `on_step` once per vectorized step (returning False stops training),
            `on_rollout_start` / `on_rollout_end` around the steps between two updates of the tables
        :param log_interval: dump the logs every this many finished episodes (None: never)
        :param tb_log_name: tensorboard run name, by default the class name (runs are numbered `<tb_log_name>_<n>`)
        :param reset_num_timesteps: False continues the counters and the running episodes
        :param progress_bar: show a progress bar (needs tqdm and rich)

        Ctrl-C (SIGINT, in the main thread, unless a handler of yours is installed) stops training at the end of
        the current vectorized step: every finished episode is learnt from, the running ones stay for the next
        `learn(..., reset_num_timesteps=False)`, `num_timesteps` counts the steps taken, and the KeyboardInterrupt
        reaches the caller (`callback.on_training_end` is not called, as in SB3). A second Ctrl-C while the first
        is pending raises at once, except inside the updates of the log and the tables (the state stays
        consistent; if it lands in `env.step`, the next `learn` resets the env, which may have stepped unseen).
        """
        if self.env is None:
            raise ValueError("this model has no env: pass one to the constructor, to load(), or call set_env()")
        total_timesteps = check_integer("total_timesteps", total_timesteps, low=0)
        log_interval = check_integer("log_interval", log_interval, low=1, none_ok=True)
        self._check_hyperparameters()
        self._clock.recency = self.recency_in_use  # a recency set since the last learn weighs from now on
        tb_log_name = tb_log_name or type(self).__name__
        # a Ctrl-C from here on waits for a consistent state; an env made from an id starts at random only here
        with deferred_interrupts() as interrupts, random_starts_while_learning(self.env):
            env_was_reset = reset_num_timesteps or self._last_obs is None
            episodes_before, self._truncated_dropped = self._episodes_seen, 0
            total_timesteps, callback = self._setup_learn(
                int(total_timesteps), callback, reset_num_timesteps, tb_log_name, progress_bar
            )
            n_envs = self.env.num_envs
            self._episodes_per_update, self._steps_per_update, wait = update_rule(self.episodes_per_update, n_envs)
            if env_was_reset or self._log is None or self._log.n_envs != n_envs:
                self._log = self.log_class(n_envs)
                self._at_start = np.ones(n_envs, dtype=bool)
            self._log.wait_fraction = wait
            if getattr(self, "_poisoned", None) is None or self._poisoned.size != n_envs or env_was_reset:
                self._poisoned = np.zeros(n_envs, dtype=bool)
            self._episode_cut = episode_cut(self.max_episode_steps, self.env, self.n_states)
            self._check_starts()
            self._on_learn_start()
            callback.on_training_start(locals(), globals())
            try:
                self._run(total_timesteps, callback, log_interval, interrupts)
            finally:
                self._flush()  # the finished episodes, even on a KeyboardInterrupt (the flush defers SIGINT)
        if not logger_is_read(self.logger):
            self._record_logs()  # a plain in-memory logger keeps the final figures in name_to_value
        self._warn_if_truncations_dropped(self._episodes_seen - episodes_before)
        callback.on_training_end()
        return self

    def _run(
        self, total_timesteps: int, callback: BaseCallback, log_interval: int | None, interrupts: InterruptGuard
    ) -> None:
        """Step the envs to `total_timesteps`; a deferred Ctrl-C is raised only between steps (see `learn`).

        Recording a step (log, finished episodes, updates, counters) is a critical section of `interrupts`; a
        Ctrl-C is raised at the end of the step, after the callback, when the log and the tables agree.
        """
        env, log, indexer = self.env, self._log, self.indexer
        n_envs = env.num_envs
        limit = self._episode_cut
        next_log = (self._episode_num // log_interval + 1) * log_interval if log_interval else None
        logs_are_seen = logger_is_read(self.logger)
        interrupts.check()  # a Ctrl-C during the set-up
        callback.on_rollout_start()  # a rollout: the steps between two updates of the tables
        while self.num_timesteps < total_timesteps:
            states = indexer.index_batch(self._last_obs)
            if self._start_watch is not None and self._last_episode_starts.any():
                self._watch_starts(states[self._last_episode_starts])
            actions = self._select_actions(states, self._at_start)
            env_actions = actions + self._action_start if self._action_start else actions
            recorded = False
            try:
                new_obs, rewards, dones, infos = env.step(env_actions)
                with interrupts:
                    if not np.isfinite(rewards).all():
                        rewards = self._nonfinite_rewards(rewards, states, actions)
                    self.num_timesteps += n_envs
                    log.append(states, actions, rewards)
                    if dones.any():
                        self._finish(dones.nonzero()[0], infos)
                    if log.n_pending and self._learning_due(log):
                        self._update(callback)
                    starts = dones if dones.dtype == np.bool_ else np.asarray(dones, dtype=bool)
                    self._last_episode_starts = starts
                    if limit is not None and log.may_have_reached(limit):
                        cut, new_obs = self._cut_long_episodes(limit, new_obs)
                        if log.n_pending:
                            self._update(callback)  # the cut episodes at once, and any others pending
                        starts = starts | cut
                    self._at_start = starts
                    self._last_obs = new_obs
                    recorded = True
            except KeyboardInterrupt:
                if not recorded:  # a second Ctrl-C in env.step: the env may have stepped unseen, so start afresh
                    self._last_obs = None
                raise
            self._current_progress_remaining = 1.0 - self.num_timesteps / total_timesteps if total_timesteps else 0.0
            callback.update_locals(locals())
            if not callback.on_step():
                interrupts.check()
                break
            if next_log is not None and self._episode_num >= next_log:
                if logs_are_seen:
                    self.dump_logs()
                next_log = (self._episode_num // log_interval + 1) * log_interval
            interrupts.check()
        callback.on_rollout_end()  # the last update is `learn`'s flush of what is pending

    def _watch_starts(self, states: np.ndarray) -> None:
        self._start_watch.add(states)
        if self._start_watch.done:
            self._start_watch = None
            self._starts_checked = True

    def _finish(self, finished: np.ndarray, infos: list[dict[str, Any]]) -> None:
        """Record the finished episodes' statistics and hand them to the log, pending until `_learning_due`."""
        truncated = np.zeros(finished.size, dtype=bool)
        key = self._truncation_key
        for j, i in enumerate(finished.tolist()):
            info = infos[i]
            if info.get(key, False):
                truncated[j] = True
            episode = info.get("episode")
            if episode is not None:
                self.ep_info_buffer.append(episode)
            success = info.get("is_success")
            if success is not None:
                self.ep_success_buffer.append(success)
        self._episode_num += finished.size
        self._episodes_seen += finished.size
        finished, truncated = self._drop_poisoned(finished, truncated)
        self._log.end(finished, truncated)

    def _learning_due(self, log: EpisodeLog) -> bool:
        """Whether the pending episodes reach one of the limits of `update_rule`: episodes, steps or wait."""
        return (
            log.n_pending >= self._episodes_per_update
            or (self._steps_per_update is not None and log.pending_steps >= self._steps_per_update)
            or (log.due is not None and log.t >= log.due)
        )

    def _nonfinite_rewards(self, rewards: np.ndarray, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """A NaN or infinite reward: refuse it where it enters (the tables stay as they are), or skip its episode.

        As SB3's VecCheckNan does, the error names where it came from: the env, its state, the action and the
        step of the episode. With `nonfinite_rewards="skip"` the episode is not learnt from, with a warning.
        """
        bad = np.flatnonzero(~np.isfinite(rewards))
        i = int(bad[0])
        step = int(self._log.lengths()[i]) + 1
        action = int(actions[i]) + self._action_start
        state = self.indexer.observation(int(states[i]))
        where = (
            f"env {i} returned the reward {float(rewards[i])!r} at step {step} of an episode, after action {action} "
            f"in state {state!r} ({bad.size} env(s) did)"
        )
        if self.nonfinite_rewards == "raise":
            raise ValueError(
                f"{where}: a non-finite reward would make every value of the episode non-finite for good; nothing "
                "of this episode was learnt. Fix the env, or pass nonfinite_rewards='skip' to learn without such "
                "episodes"
            )
        if not self._nonfinite_warned:
            self._nonfinite_warned = True
            warn(f"{where}: its episode is not learnt from (nonfinite_rewards='skip')")
        self._poisoned[bad] = True
        return np.where(np.isfinite(rewards), rewards, 0.0).astype(rewards.dtype, copy=False)

    def _drop_poisoned(self, envs: np.ndarray, truncated: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Forget the ending episodes that had a non-finite reward; the others, with their truncation flags."""
        poisoned = self._poisoned[envs]
        if not poisoned.any():
            return envs, truncated
        self._log.drop(envs[poisoned])
        self._poisoned[envs[poisoned]] = False
        return envs[~poisoned], truncated[~poisoned]

    def _update(self, callback: BaseCallback) -> None:
        """Learn from the pending episodes: the end of one SB3 rollout and the start of the next."""
        callback.on_rollout_end()
        self._flush()
        callback.on_rollout_start()

    def _flush(self) -> None:
        """Learn from every pending finished episode, in a critical section: a Ctrl-C cannot cut it in half."""
        if self._log is not None and self._log.n_pending:
            with shielded():
                self._learn_from(*self._log.pop_pending())

    def _cut_long_episodes(self, limit: int, new_obs: Any) -> tuple[np.ndarray, Any]:
        """End running episodes of `limit` steps as truncated there (for `_run` to learn from at once), and start
        new episodes in their envs.

        The envs are reset one by one where the VecEnv allows it (`env_method("reset")`: DummyVecEnv,
        SubprocVecEnv), so that a start-randomising env starts anew; elsewhere the env goes on from where it is.
        Either way the next step is an episode start for action selection (with exploring starts its action is
        random), which breaks the loop of a deterministic greedy policy. Returns (mask of the envs cut, the
        observations with the reset envs' first ones).
        """
        envs = np.flatnonzero(self._log.lengths() >= limit)
        if not self._long_episode_warned:
            self._long_episode_warned = True
            warn(
                f"{type(self).__name__}: an episode has run {limit} steps without ending (the env has no time limit "
                "of its own and the policy loops): it is learnt from as an episode truncated there, and the env "
                "starts a new one. This is expected early in training; to choose the cut, give the env a time limit "
                "(gym.make(id, max_episode_steps=N), gymnasium.wrappers.TimeLimit, or on the command line --env-kwargs "
                "'{\"max_episode_steps\": N}') or set the algorithm's max_episode_steps",
            )
        self._episodes_seen += envs.size
        kept, truncated = self._drop_poisoned(envs, np.ones(envs.size, dtype=bool))
        self._log.end(kept, truncated)
        new_obs = self._reset_envs(envs, new_obs)
        cut = np.zeros(self._log.n_envs, dtype=bool)
        cut[envs] = True
        return cut, new_obs

    def _reset_envs(self, envs: np.ndarray, obs: Any) -> Any:
        """Reset single envs of the VecEnv where it allows it; the observations with their new first ones."""
        if not self._can_reset_envs:
            return obs
        try:
            results = self.env.env_method("reset", indices=envs.tolist())
        except (AttributeError, NotImplementedError, TypeError, ValueError):
            self._can_reset_envs = False
            return obs
        obs = copy_observations(obs)
        for i, result in zip(envs.tolist(), results, strict=True):
            first = result[0] if isinstance(result, tuple) and len(result) == 2 else result
            set_observation(obs, i, first)
        return obs

    def _warn_if_truncations_dropped(self, episodes: int) -> None:
        """Once per model: most episodes of a `learn` were cut and, with learn_from_truncated=False, thrown away."""
        dropped = self._truncated_dropped
        if getattr(self, "_truncations_warned", False) or dropped == 0 or 2 * dropped < episodes:
            return
        self._truncations_warned = True
        warn(
            f"{type(self).__name__}: {dropped} of the {episodes} episodes of this learn() were cut by a time limit "
            f"and, with learn_from_truncated=False, not learnt from ({int(self.visited.sum())} of {self.n_states} "
            "states visited so far). Set learn_from_truncated=True to learn from them as if they had ended where "
            "they were cut, or give the env a longer time limit"
        )

    def _learn_from(self, batch: EpisodeBatch, truncated: np.ndarray) -> None:
        if not self.learn_from_truncated and truncated.any():
            self._truncated_dropped += int(truncated.sum())
            keep = ~truncated
            if not keep.any():
                return
            batch = batch.subset(keep)
        self._train(batch)
        self._n_updates += 1

    # ------------------------------------------------------------------------------------- logging
    def _record_train_stats(self) -> None:
        """Subclasses record their `train/` figures here."""

    def dump_logs(self) -> None:
        """Write the logs: episodes, fps, episode return and length, and the subclass's `train/` figures."""
        self._record_logs()
        self.logger.dump(step=self.num_timesteps)

    def _record_logs(self) -> None:
        """Record (without dumping) what `dump_logs` writes."""
        time_elapsed = max((time.time_ns() - self.start_time) / 1e9, sys.float_info.epsilon)
        fps = int((self.num_timesteps - self._num_timesteps_at_start) / time_elapsed)
        self.logger.record("time/episodes", self._episode_num, exclude="tensorboard")
        if self.ep_info_buffer:
            self.logger.record("rollout/ep_rew_mean", safe_mean([ep["r"] for ep in self.ep_info_buffer]))
            self.logger.record("rollout/ep_len_mean", safe_mean([ep["l"] for ep in self.ep_info_buffer]))
        if self.ep_success_buffer:
            self.logger.record("rollout/success_rate", safe_mean(self.ep_success_buffer))
        self.logger.record("time/fps", fps)
        self.logger.record("time/time_elapsed", int(time_elapsed), exclude="tensorboard")
        self.logger.record("time/total_timesteps", self.num_timesteps, exclude="tensorboard")
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self._record_train_stats()
