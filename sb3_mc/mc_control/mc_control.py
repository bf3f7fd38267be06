"""`MonteCarloControl`: Monte Carlo control with exploring starts or epsilon-soft policies (Sutton & Barto 5.3-5.4)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, ClassVar

import numpy as np
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv

from envs.checks import check_flag
from sb3_mc.common.averaging import accumulate
from sb3_mc.common.episode_log import EpisodeBatch
from sb3_mc.common.hyperparameters import (
    HyperparameterError,
    check_alpha,
    check_epsilon,
    check_integer,
    check_non_negative,
)
from sb3_mc.common.q_tables import QTableViews
from sb3_mc.common.returns import discounted_returns, first_visit_mask, sorted_unique
from sb3_mc.common.start_placement import StartPlacer, start_placer
from sb3_mc.common.tabular_algorithm import TabularMonteCarlo
from sb3_mc.common.time_limits import env_time_limit
from sb3_mc.common.user_warnings import warn
from sb3_mc.mc_control.greedy_loops import GreedyLoops
from sb3_mc.mc_control.racing_starts import RacingStarts
from sb3_mc.mc_control.stale_returns import StaleReturns
from sb3_mc.mc_control.tabular_policy import TabularPolicy

#: How exploring starts choose where an episode starts (see `start_rule`).
START_RULES = ("uniform", "racing")


class MonteCarloControl(QTableViews, TabularMonteCarlo):
    """Tabular Monte Carlo control: generalised policy iteration from the returns of finished episodes.

    Every batch of finished episodes (those that ended in the same vectorized step) is evaluated at once
    (returns, first-visit masks and averaging as array operations), then the greedy policy is improved in the
    states those episodes visited. Exploration comes from exploring starts (Sutton & Barto 5.3: the first action
    of every episode is uniformly random, the start state comes from the env), from an epsilon-soft behaviour
    (5.4), or both. Episodes cut by a time limit count as if they had ended there, so that the returns of a
    policy that loops until the limit are as bad as they look and drive the greedy policy out of the loop. In a
    deterministic env such a loop is not stepped to the limit: its returns are known once it closes (`cut_loops`).

    :param policy: "TabularPolicy" (or the class)
    :param env: a Gymnasium env, an env id or a VecEnv with tabular spaces (an id is made with random starts when
        exploring_starts=True)
    :param gamma: discount factor in (0, 1]
    :param exploring_starts: make the first action of every episode uniformly random
    :param start_rule: with exploring starts, "uniform" (the textbook's) or "racing": each new episode starts at
        the pair closest to beating its state's greedy action, in standard errors (`racing_starts`; needs a VecEnv
        that can place its copies, such as GridWorldVecEnv)
    :param first_visit: average only the return of each state-action pair's first visit per episode (False: every)
    :param alpha: None for (recency-weighted) sample averages, or a constant step size in (0, 1]
    :param recency: with alpha=None, returns weigh tau**recency on the recency clock: an integer 0-20 (0: plain
        sample averages) or "auto", 2 log10(state-action pairs) within 3..10 (see `sb3_mc.common.averaging`)
    :param recency_horizon: episodes at which the recency clock levels off: "auto" (600 per state-action pair /
        recency), a number, or None (never)
    :param refresh_returns: with alpha=None, when a state's greedy action changes to one worth more than
        refresh_gain more, the pairs seen to lead into it keep at most this many fresh returns' weight
        (`stale_returns`); None: never
    :param refresh_gain: the rise in a state's greedy value, in return units, that makes refresh_returns apply
    :param epsilon: probability of a uniformly random action at every step, in [0, 1], or an SB3 schedule
        (callable of progress_remaining); 0 acts greedily
    :param switch_margin: a state's greedy action changes only when another one's value exceeds it by more than
        this (0: plain greedy; exact ties are broken at random, seeded)
    :param learn_from_truncated: learn from episodes cut by a time limit, as if they had ended there
    :param cut_loops: in an env that its model `P` says is deterministic, end a greedy episode when it comes back to
        a state, with the returns of its loop repeated to the time limit, instead of stepping it there (first-visit
        averages, epsilon 0, a DummyVecEnv or SubprocVecEnv; `greedy_loops`)
    :param max_episode_steps: learn from a running episode as truncated after this many steps and start anew:
        "auto" (only in envs without a time limit, after 2 steps per state, at least 100), an integer, or None
    :param episodes_per_update: learn once this many episodes have finished; None: 16 or 1024 steps' worth, with
        more than 64 envs a quarter of theirs (see `update_rule`)
    :param nonfinite_rewards: what a NaN or infinite reward does: "raise" (a ValueError naming env, state, action
        and step) or "skip" (its episode is not learnt from)
    :param policy_kwargs: extra arguments of the policy (`q_init`: the initial Q value)
    :param stats_window_size: episodes averaged for the rollout/ logs
    :param tensorboard_log: tensorboard log folder (None: no tensorboard)
    :param verbose: 0 silent, 1 info, 2 debug
    :param seed: seed of every random generator involved (env, exploration, tie breaks)
    :param device: "cpu" or "auto" (the tables live on the CPU)
    :param _init_setup_model: build the tables at construction (False when loading)
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"TabularPolicy": TabularPolicy}
    policy: TabularPolicy

    def __init__(
        self,
        policy: str | type[TabularPolicy],
        env: GymEnv | str | None,
        gamma: float = 1.0,
        exploring_starts: bool = True,
        start_rule: str = "uniform",
        first_visit: bool = True,
        alpha: float | None = None,
        recency: int | str = "auto",
        recency_horizon: float | str | None = "auto",
        refresh_returns: int | None = None,
        refresh_gain: float = 0.003,
        epsilon: float | Callable[[float], float] = 0.0,
        switch_margin: float = 0.0,
        learn_from_truncated: bool = True,
        cut_loops: bool = True,
        max_episode_steps: int | str | None = "auto",
        episodes_per_update: int | None = None,
        nonfinite_rewards: str = "raise",
        policy_kwargs: dict[str, Any] | None = None,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: str = "cpu",
        _init_setup_model: bool = True,
    ) -> None:
        self.alpha = alpha
        self.epsilon = epsilon
        self.switch_margin = switch_margin
        self.exploring_starts = exploring_starts
        self.start_rule = start_rule
        self.cut_loops = cut_loops
        self.refresh_returns = refresh_returns
        self.refresh_gain = refresh_gain
        self._refresh: StaleReturns | None = None
        self._loops: GreedyLoops | None = None
        self._loops_ended = 0
        self._racing: RacingStarts | None = None
        self._placer: StartPlacer | None = None
        super().__init__(
            policy=policy,
            env=env,
            gamma=gamma,
            first_visit=first_visit,
            learn_from_truncated=learn_from_truncated,
            max_episode_steps=max_episode_steps,
            episodes_per_update=episodes_per_update,
            nonfinite_rewards=nonfinite_rewards,
            recency=recency,
            recency_horizon=recency_horizon,
            exploring_starts=exploring_starts,
            policy_kwargs=policy_kwargs,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            verbose=verbose,
            seed=seed,
            device=device,
            _init_setup_model=_init_setup_model,
        )
        if _init_setup_model:
            self._setup_model()

    def _check_hyperparameters(self) -> None:
        super()._check_hyperparameters()
        self.alpha = check_alpha(self.alpha)
        self.switch_margin = check_non_negative("switch_margin", self.switch_margin)
        self.exploring_starts = check_flag(self.exploring_starts, "exploring_starts")
        self.cut_loops = check_flag(getattr(self, "cut_loops", True), "cut_loops")  # absent from older saves
        self.refresh_returns = check_integer("refresh_returns", getattr(self, "refresh_returns", None), none_ok=True)
        self.refresh_gain = check_non_negative("refresh_gain", getattr(self, "refresh_gain", 0.003))
        if self.refresh_returns is not None and self.alpha is not None:
            raise HyperparameterError(
                f"refresh_returns caps the weights of sample averages, and alpha={self.alpha} averages with a "
                "constant step size instead: set refresh_returns=None or alpha=None"
            )
        if self.start_rule not in START_RULES:
            allowed = " or ".join(map(repr, START_RULES))
            raise HyperparameterError(f"start_rule must be {allowed}, got {self.start_rule!r}")
        if self.start_rule == "racing" and not self.exploring_starts:
            raise HyperparameterError(
                "start_rule='racing' chooses where exploring starts start: set exploring_starts=True as well"
            )
        self._sync_exploration()

    def _sync_exploration(self) -> None:
        self.epsilon = check_epsilon(self.epsilon)
        progress = getattr(self, "_current_progress_remaining", 1.0)
        self.exploration_rate = float(self.epsilon(progress) if callable(self.epsilon) else self.epsilon)
        if isinstance(getattr(self, "policy", None), TabularPolicy):
            self.policy.epsilon = self.exploration_rate

    def _setup_model(self) -> None:
        self._setup_common()
        self._setup_q_tables(self.exploration_rate)

    def _excluded_save_params(self) -> list[str]:
        # the placer holds the env, the loop finder a table per env; learn makes both anew
        return [*super()._excluded_save_params(), "_placer", "_loops", "_ends_known_episodes"]

    def _switch_margin(self) -> float:
        return self.switch_margin

    # ----------------------------------------------------------------------------------- learning
    def _select_actions(self, states: np.ndarray, at_start: np.ndarray) -> np.ndarray:
        actions = self._greedy[states]
        if callable(self.epsilon):
            self.exploration_rate = float(self.epsilon(self._current_progress_remaining))
            self.policy.epsilon = self.exploration_rate
        explore_all = self.exploration_rate > 0.0
        if not explore_all and not (self.exploring_starts and at_start.any()):
            return actions
        uniform, random_actions = self._random_block(actions.size)
        explore = uniform < self.exploration_rate if explore_all else at_start
        if explore_all and self.exploring_starts:
            explore = explore | at_start
        actions = np.where(explore, random_actions, actions)
        if self._racing is not None and at_start.any():
            actions = self._race(states, at_start, actions)
        return actions

    def _on_learn_start(self) -> None:
        """The loop finder (`cut_loops`) and, with start_rule="racing", the racing statistics for this env (kept
        across learn calls), if it can place."""
        self._loops = None
        greedy_acts = callable(self.epsilon) or self.epsilon == 0.0  # a schedule may come down to 0
        if (
            self.cut_loops
            and greedy_acts
            and self.first_visit
            and self.indexer.kind == "discrete"
            and self.indexer.offset == 0
        ):
            limits = [limit for limit in (env_time_limit(self.env), self._episode_cut) if limit is not None]
            horizon = min(limits) if limits else None
            self._loops = GreedyLoops.for_env(self.env, self.n_states, horizon, self.gamma)
        self._ends_known_episodes = self._loops is not None
        self._refresh = self._stale_returns()
        if self.start_rule != "racing":
            self._racing = None
            return
        self._placer = start_placer(self.env) if self.indexer.kind == "discrete" else None
        if self._placer is None:
            if not getattr(self, "_racing_warned", False):
                self._racing_warned = True
                warn(
                    f"start_rule='racing' needs a VecEnv that can put its copies in chosen states, with Discrete "
                    f"observations (GridWorldVecEnv, or a DummyVecEnv or SubprocVecEnv of grid worlds or of envs "
                    f"wrapped in ExploringStarts); {type(self.env).__name__} cannot, so exploring starts stay uniform"
                )
            self._racing = None
            return
        states = self.indexer.index_batch(self._placer.placeable_starts())
        racing = getattr(self, "_racing", None)
        if racing is None or not np.array_equal(racing.start_states, states) or racing.weights.size != self._q.size:
            self._racing = RacingStarts(self.n_states, self.n_actions, states)

    def _stale_returns(self) -> StaleReturns | None:
        """The refresh rule's record for this learn call: kept across calls on tables of the same size, with the
        settings as they are now."""
        if self.refresh_returns is None:
            return None
        kept = getattr(self, "_refresh", None)
        if kept is not None and kept.n_pairs == self._q.size:
            kept.returns, kept.gain = float(self.refresh_returns), self.refresh_gain
            return kept
        return StaleReturns(self.n_states, self.n_actions, self.refresh_returns, self.refresh_gain)

    def _end_known_episodes(self, states: np.ndarray, new_obs: Any) -> tuple[np.ndarray | None, Any]:
        """End the greedy loops the step closed, with the returns of the loop repeated to the limit (`cut_loops`)."""
        assert self._loops is not None and self._log is not None  # called only with a loop finder
        if self.exploration_rate > 0.0:
            return None, new_obs
        ends = self._loops.closed(self._log, states, self.indexer.index_batch(new_obs), self._greedy)
        if not ends.envs.size:
            return None, new_obs
        self._loops_ended += ends.envs.size
        lengths = np.full(ends.envs.size, self._loops.horizon)  # each would have run to the limit
        return self._end_as_truncated(ends.envs, new_obs, ends.tails, ends.totals, lengths)

    def _race(self, states: np.ndarray, at_start: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """Put the copies starting an episode where the racing rule says (once past its warm-up); their actions."""
        racing = self._racing
        assert racing is not None and self.env is not None  # only called with racing on
        copies = np.flatnonzero(at_start)
        if self._episodes_seen >= racing.warm_up:
            new_states, first = racing.choose(copies.size, self._q, self._greedy, self._rng, self._n_updates)
            assert self._placer is not None  # set with _racing by _on_learn_start
            self._last_obs = self._placer.place(copies, new_states + self.indexer.offset, self._last_obs)
            states[copies] = new_states
            actions = actions.copy()
            actions[copies] = first
        racing.started(copies, states[copies], actions[copies], self.env.num_envs)
        return actions

    def _train(self, batch: EpisodeBatch) -> None:
        """Evaluate the batch's returns into Q, then make the policy greedy in the states they touched."""
        returns = discounted_returns(batch.rewards, self.gamma)
        keys = batch.states * self.n_actions + batch.actions
        mask = first_visit_mask(keys, batch.valid) if self.first_visit else batch.valid
        assert self._clock is not None  # made by _setup_common
        t_ref = self._clock.t_ref
        weight = self._recency_weight([self._w_flat])
        refresh = self._refresh
        if refresh is not None:
            refresh.observe(batch, keys)
        if self._racing is not None:  # the same weights; the clock may just have rescaled the older ones
            self._racing.record(keys[mask], returns[mask], weight, (self._clock.t_ref / t_ref) ** self._clock.recency)
        touched = accumulate(self._q_flat, self._w_flat, self._n_flat, keys[mask], returns[mask], self.alpha, weight)
        changed, old = self._improve(sorted_unique(touched // self.n_actions))
        if refresh is not None and changed.size:  # the pairs before a risen state keep refresh_returns' weight
            stale = refresh.stale(changed, old, self._greedy[changed], self._q)
            limit = refresh.returns * weight
            self._w_flat[stale] = np.minimum(self._w_flat[stale], limit)
            if self._racing is not None:
                self._racing.cap(stale, limit)

    def _record_train_stats(self) -> None:
        self.logger.record("train/states_visited", int(self.visited.sum()))
        self.logger.record("train/pairs_visited", int(np.count_nonzero(self._n)))
        self.logger.record("train/policy_changes", self._last_update_changes)
        if self._refresh is not None:
            self.logger.record("train/refreshed_pairs", self._refresh.caps)
        if callable(self.epsilon) or self.exploration_rate > 0:
            self.logger.record("train/exploration_rate", float(self.exploration_rate))
