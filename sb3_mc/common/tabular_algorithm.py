"""`TabularMonteCarlo`: the SB3 learn loop shared by Monte Carlo control and prediction.

It steps the VecEnv, keeps the steps of running episodes in an `EpisodeLog`, and hands every batch of
finished episodes to the subclass's `_train`. Callbacks, logging, progress bar, exact step counts and
episodes that continue across `learn` calls follow SB3's conventions. The rest of the class comes from mixins
in modules of their own: saving and loading (`persistence`), non-finite rewards (`nonfinite_rewards`), the
cutting of long episodes (`episode_cuts`) and the logs (`train_logs`); the checks of SB3's own arguments are in
`arguments`, those of the hyperparameters in `hyperparameters`.
"""

from __future__ import annotations

import inspect
from typing import Any, ClassVar, TypeVar, cast

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback

from envs.checks import check_flag
from envs.step_infos import StepInfos
from sb3_mc.common.arguments import check_construction_arguments, check_env_spaces
from sb3_mc.common.averaging import RecencyClock, auto_horizon, auto_recency
from sb3_mc.common.env_ids import qualified_id
from sb3_mc.common.episode_cuts import LongEpisodeCuts
from sb3_mc.common.episode_infos import EpisodeInfoBuffer
from sb3_mc.common.episode_log import EpisodeBatch, EpisodeLog
from sb3_mc.common.exploring_starts import (
    fixed_start_message,
    make_env,
    random_starts_while_learning,
    starts_only_while_learning,
)
from sb3_mc.common.hyperparameters import (
    GAMMA_MIN,
    HyperparameterError,
    check_integer,
    check_max_episode_steps,
    check_recency,
    check_recency_horizon,
    check_seed,
    check_unit_interval,
)
from sb3_mc.common.interrupts import InterruptGuard, deferred_interrupts, shielded
from sb3_mc.common.nonfinite_rewards import NonfiniteRewards, check_nonfinite_rewards
from sb3_mc.common.observation_check import checked
from sb3_mc.common.persistence import Persistence
from sb3_mc.common.random_streams import algorithm_stream, global_seed, policy_stream
from sb3_mc.common.start_check import StartWatch, env_randomizes_starts
from sb3_mc.common.tabular_spaces import StateIndexer, check_tabular_spaces
from sb3_mc.common.time_limits import episode_cut
from sb3_mc.common.train_logs import TrainLogs, logger_is_read
from sb3_mc.common.user_warnings import warn

__all__ = ["TabularMonteCarlo", "algorithm_stream", "global_seed", "policy_stream", "update_rule"]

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
    while the others loop. With many envs a fixed step limit would update every few steps, a few episodes at a
    time; more than 64 episodes per update learns less per step.
    """
    if episodes_per_update is not None:
        return episodes_per_update, None, None
    if n_envs <= MANY_ENVS:
        return DEFAULT_EPISODES_PER_UPDATE, STEPS_PER_UPDATE, None
    return min(int(n_envs * WAIT_FRACTION), MAX_EPISODES_PER_UPDATE), None, WAIT_FRACTION


class TabularMonteCarlo(Persistence, NonfiniteRewards, LongEpisodeCuts, TrainLogs):
    """Base of the tabular Monte Carlo algorithms (not used directly).

    Subclasses implement `_select_actions(states, at_start)` (0-based action indices) and `_train(batch)`, which
    learns from a batch of finished episodes. An env id is made here, with random start states when
    `exploring_starts` is set. The arguments are those of the subclasses, which document them.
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
        recency: int | str = 0,
        recency_horizon: float | str | None = None,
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
        self.recency, self.recency_horizon = recency, recency_horizon
        self._checked_hyperparameters()
        self._hyperparameters_fresh = _init_setup_model  # _setup_model, next, need not check them again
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
        check_env_spaces(env)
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
        self._long_cuts = 0  # episodes cut by max_episode_steps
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
        """Check the hyperparameters as they are now and normalise them (subclasses add theirs)."""
        self.gamma = check_unit_interval("gamma", self.gamma, low_open=False, low=GAMMA_MIN)
        self.first_visit = check_flag(self.first_visit, "first_visit")
        self.max_episode_steps = check_max_episode_steps(self.max_episode_steps)
        self.episodes_per_update = check_integer("episodes_per_update", self.episodes_per_update, none_ok=True)
        self.learn_from_truncated = check_flag(self.learn_from_truncated, "learn_from_truncated")
        self.nonfinite_rewards = check_nonfinite_rewards(self.nonfinite_rewards)
        self.recency = check_recency(self.recency)
        self.recency_horizon = check_recency_horizon(self.recency_horizon)

    def _checked_hyperparameters(self) -> None:
        """`_check_hyperparameters`, every refusal a `HyperparameterError` (`load` passes those on as they are).

        Called at construction, by `_setup_model` (after `load` has applied `custom_objects` and keyword
        arguments), at the start of every `learn` and by `save`, so that a value changed in between is checked
        and used.
        """
        try:
            self._check_hyperparameters()
        except HyperparameterError:
            raise
        except ValueError as error:  # the checks shared with the envs (envs.checks) raise plain ValueErrors
            raise HyperparameterError(str(error)) from error

    def _setup_common(self) -> None:
        """What every subclass's `_setup_model` needs: the state indexer, the recency clock, a random generator."""
        if not self.__dict__.pop("_hyperparameters_fresh", False):
            self._checked_hyperparameters()
        self.indexer = StateIndexer(self.observation_space)
        self.n_states = self.indexer.n_states
        assert isinstance(self.action_space, spaces.Discrete)  # SB3 took only a Discrete one (supported_action_spaces)
        self.n_actions = int(self.action_space.n)
        self._action_start = int(self.action_space.start)
        self._log = None
        self._at_start = None
        self._truncation_key = "TimeLimit.truncated"
        if getattr(self, "_clock", None) is None:
            self._clock = RecencyClock(self.recency_in_use)
        self._set_clock()
        self.set_random_seed(self.seed)

    # ------------------------------------------------------------------------------------- recency
    @property
    def recency_in_use(self) -> int:
        """The exponent of the recency weights: `recency`, or what "auto" makes of this env's state-action pairs."""
        if self.recency == "auto":
            return auto_recency(self.n_states * self.n_actions)
        return int(self.recency)

    @property
    def recency_horizon_in_use(self) -> float | None:
        """The episodes at which the recency clock levels off: `recency_horizon`, or what "auto" makes of it."""
        if self.recency_horizon == "auto":
            return auto_horizon(self.n_states * self.n_actions, self.recency_in_use)
        return None if self.recency_horizon is None else float(self.recency_horizon)

    def _set_clock(self) -> None:
        """Weigh with the recency and horizon set now (a value set since the last learn weighs from now on)."""
        assert self._clock is not None  # made by _setup_common
        self._clock.configure(self.recency_in_use, self.recency_horizon_in_use)

    def _clock_time(self) -> float:
        """The recency clock's time now (see `sb3_mc.common.averaging`)."""
        assert self._clock is not None  # made by _setup_common
        return self._clock.time(self._episodes_seen)

    def _recency_weight(self, weight_tables: list[np.ndarray]) -> float:
        """The weight of the returns of the batch being learnt (it may rescale `weight_tables`, see `RecencyClock`)."""
        assert self._clock is not None  # made by _setup_common
        return self._clock.weight(self._episodes_seen, weight_tables)

    def set_random_seed(self, seed: int | None = None) -> None:
        """SB3's set_random_seed, which also reseeds this algorithm's generator and its policy's.

        Without a seed the generators are drawn from NumPy's global one, so that SB3's global
        `stable_baselines3.common.utils.set_random_seed(n)` makes a run reproducible, as it does for DQN.
        """
        super().set_random_seed(seed)
        seed = seed if seed is not None else global_seed()
        self._rng = np.random.default_rng(algorithm_stream(seed))
        policy: Any = getattr(self, "policy", None)
        if hasattr(policy, "seed"):
            policy.seed(policy_stream(seed))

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

    #: Whether `_end_known_episodes` is called after every step (a subclass sets it in `_on_learn_start`).
    _ends_known_episodes = False

    def _end_known_episodes(self, states: np.ndarray, new_obs: Any) -> tuple[np.ndarray | None, Any]:
        """Hook: end the running episodes whose rest is known without stepping it (see `_end_as_truncated`).

        `states` are the states the step acted in, `new_obs` the observations it returned. Returns (mask of the
        envs whose episodes ended, or None; the observations, with the first ones of the envs started anew).
        """
        return None, new_obs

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
        self._checked_hyperparameters()
        self._set_clock()
        tb_log_name = tb_log_name or type(self).__name__
        # a Ctrl-C from here on waits for a consistent state; an env made from an id starts at random only here
        with deferred_interrupts() as interrupts, random_starts_while_learning(self.env):
            env_was_reset = reset_num_timesteps or self._last_obs is None
            episodes_before, self._truncated_dropped = self._episodes_seen, 0
            total_timesteps, callback = self._setup_learn(
                int(total_timesteps), callback, reset_num_timesteps, tb_log_name, progress_bar
            )
            if not isinstance(self.ep_info_buffer, EpisodeInfoBuffer):  # SB3 made a deque: one that takes arrays too
                assert self.ep_info_buffer is not None  # made by _setup_learn
                self.ep_info_buffer = EpisodeInfoBuffer(self.ep_info_buffer, maxlen=self.ep_info_buffer.maxlen)
            n_envs = self.env.num_envs
            self._episodes_per_update, self._steps_per_update, wait = update_rule(self.episodes_per_update, n_envs)
            if env_was_reset or self._log is None or self._log.n_envs != n_envs:
                self._log = self.log_class(n_envs)
                self._at_start = np.ones(n_envs, dtype=bool)
            self._log.wait_fraction = wait
            poisoned = getattr(self, "_poisoned", None)  # absent from a loaded model
            if poisoned is None or poisoned.size != n_envs or env_was_reset:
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
        assert env is not None and log is not None and self._at_start is not None  # learn() made them
        n_envs = env.num_envs
        limit = self._episode_cut
        next_log = (self._episode_num // log_interval + 1) * log_interval if log_interval else None
        logs_are_seen = logger_is_read(self.logger)
        interrupts.check()  # a Ctrl-C during the set-up
        callback.on_rollout_start()  # a rollout: the steps between two updates of the tables
        while self.num_timesteps < total_timesteps:
            states = indexer.index_batch(self._last_obs)
            episode_starts = cast(np.ndarray, self._last_episode_starts)  # set by _setup_learn, then each step
            if self._start_watch is not None and episode_starts.any():
                self._watch_starts(states[episode_starts])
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
                    if self._ends_known_episodes:
                        known, new_obs = self._end_known_episodes(states, new_obs)
                        if known is not None:
                            starts = starts | known
                    self._at_start = starts
                    self._last_obs = new_obs  # type: ignore[assignment]  # SB3 types _last_obs narrower than VecEnvObs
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
                assert log_interval is not None  # next_log is None without one
                next_log = (self._episode_num // log_interval + 1) * log_interval
            interrupts.check()
        callback.on_rollout_end()  # the last update is `learn`'s flush of what is pending

    def _watch_starts(self, states: np.ndarray) -> None:
        assert self._start_watch is not None  # called only while there is one
        self._start_watch.add(states)
        if self._start_watch.done:
            self._start_watch = None
            self._starts_checked = True

    def _finish(self, finished: np.ndarray, infos: list[dict[str, Any]]) -> None:
        """Record the finished episodes' statistics and hand them to the log, pending until `_learning_due`.

        A native VecEnv's infos carry the finished episodes as arrays (`StepInfos.finished`): read as they are
        while nothing has read the dicts (a wrapper or callback that did may have changed them).
        """
        assert self.ep_info_buffer is not None and self.ep_success_buffer is not None  # made by _setup_learn
        episodes = infos.finished if isinstance(infos, StepInfos) and not infos.built else None
        if episodes is not None and isinstance(self.ep_info_buffer, EpisodeInfoBuffer):
            truncated = episodes.truncated
            self.ep_info_buffer.add(episodes)
        else:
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
        assert self._log is not None  # learn() made it
        self._log.end(finished, truncated)

    def _learning_due(self, log: EpisodeLog) -> bool:
        """Whether the pending episodes reach one of the limits of `update_rule`: episodes, steps or wait."""
        return (
            log.n_pending >= self._episodes_per_update
            or (self._steps_per_update is not None and log.pending_steps >= self._steps_per_update)
            or (log.due is not None and log.t >= log.due)
        )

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

    def _learn_from(self, batch: EpisodeBatch, truncated: np.ndarray) -> None:
        if not self.learn_from_truncated and truncated.any():
            self._truncated_dropped += int(truncated.sum())
            keep = ~truncated
            if not keep.any():
                return
            batch = batch.subset(keep)
        self._train(batch)
        self._n_updates += 1
