"""`MonteCarloControl`: Monte Carlo control with exploring starts or epsilon-soft policies (Sutton & Barto 5.3-5.4)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, ClassVar

import numpy as np
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv

from sb3_mc.common.averaging import accumulate
from sb3_mc.common.episode_log import EpisodeBatch
from sb3_mc.common.greedy import greedy_update, random_actions
from sb3_mc.common.hyperparameters import check_averaging, check_epsilon, check_flag, check_non_negative
from sb3_mc.common.q_tables import QTableViews
from sb3_mc.common.returns import discounted_returns, first_visit_mask
from sb3_mc.common.tabular_algorithm import TabularMonteCarlo, global_seed, policy_stream
from sb3_mc.mc_control.policies import TabularPolicy

#: Episodes per state-action pair, divided by the recency, after which the recency weights level off (see
#: `_clock_time`); measured by bench/bench_mc_control.py and bench/bench_scale.py.
RECENCY_LEVEL_OFF_PER_PAIR = 600


def auto_recency(n_pairs: int) -> int:
    """recency="auto": 2 log10(state-action pairs), rounded, within 3..10 (see `MonteCarloControl`'s `recency`).

    3 for the 4x3 world (48 pairs), 5 for a 10x10 grid or FrozenLake 8x8, 6 for Blackjack, 7 for Taxi or a 30x30
    grid, 9 for a 100x100 grid: measured by bench/bench_scale.py and bench/bench_mc_control.py.
    """
    return int(min(10, max(3, round(2.0 * np.log10(max(n_pairs, 1))))))


class MonteCarloControl(QTableViews, TabularMonteCarlo):
    """Tabular Monte Carlo control: generalised policy iteration from the returns of finished episodes.

    Every batch of finished episodes (those that ended in the same vectorized step) is evaluated at once:
    returns, first-visit masks and the averaging are array operations over all of them. The greedy policy
    is then improved in the states those episodes visited.

    Exploration comes from exploring starts (Sutton & Barto 5.3: the first action of every episode is
    uniformly random and the start state comes from the env, e.g. `GridWorld4x3-v0` with
    `exploring_starts=True` or the `ExploringStarts` wrapper), from an epsilon-soft behaviour policy
    (5.4), or both.

    Episodes cut by a time limit count as if they had ended there (`learn_from_truncated=True`): the
    returns of a policy that loops until the limit are then as bad as they look, which is what drives the
    greedy policy out of the loop. With `learn_from_truncated=False` they are ignored.

    :param policy: "TabularPolicy" (or the class)
    :param env: the environment (a Gymnasium env, an env id, or a VecEnv) with tabular spaces. An env id is made
        with random start states when exploring_starts=True (the grid worlds' own option, or `ExploringStarts`)
    :param gamma: discount factor in (0, 1]; 1 is the textbook choice for episodic tasks
    :param exploring_starts: make the first action of every episode uniformly random
    :param first_visit: average the return of the first visit of each state-action pair per episode
        (False: every visit)
    :param alpha: None for (recency-weighted) sample averages, or a constant step size in (0, 1]
    :param recency: with alpha=None, a return weighs tau**recency, tau = the episodes the algorithm has seen when it
        arrives, levelling off after 600 / recency episodes per state-action pair (see `_clock_time`); 0 is the plain
        sample average (step size 1/n), an integer up to 20 or "auto" (default): 2 log10(state-action pairs),
        within 3..10 (`recency_in_use`). Early on the weights keep about the last 1/recency of the run: in
        generalised policy iteration the policy after a state keeps improving, so old returns underestimate every
        action, most of all one that is no longer greedy, which gets new returns only from exploring starts (one a
        pair per S x A episodes). The larger the world, the longer the policy keeps changing: on a 100x100 grid
        recency 3 left such actions underestimated by 3.0 and 59% of the cells optimal after 240M steps, 10 by 0.14
        and 87%; in the 4x3 world 10 forgot too fast (steps to the optimal policy with 16 envs: 119k, against 55k
        with 3). Once the clock levels off, new returns weigh alike and the noise keeps falling, so a settled
        policy stays put
    :param epsilon: probability of a uniformly random action at every step (on-policy epsilon-soft control),
        a float in [0, 1] or an SB3 schedule (callable of progress_remaining); 0 means greedy behaviour
    :param switch_margin: the greedy action of a state changes only when another action's value exceeds it by
        more than this; 0 is the plain greedy policy. Exact ties (actions never tried share `q_init`) are broken
        at random at every update, with the algorithm's seeded generator, and before any return the greedy
        action of every state is drawn at random
    :param learn_from_truncated: learn from episodes cut by a time limit (as if they had ended there)
    :param max_episode_steps: the longest an episode may run: an episode still running after this many steps is
        learnt from as truncated there, and its env starts a new episode (reset where the VecEnv allows it).
        "auto" (default): only in envs without a time limit of their own, after 2 steps per state (at least 100):
        a greedy policy that loops in such an env would otherwise never end an episode, and Monte Carlo learns
        only from episodes that end. None never cuts
    :param episodes_per_update: evaluate and improve once at least this many episodes have finished since the
        last update; None means 16, or fewer once their steps add up to 1024 (a long episode of a looping policy
        is learnt from at once); with more than 64 envs, a quarter of the envs' episodes (at most 64), or fewer
        once the first of them have waited a quarter of their length (see `update_rule`); 1 is the textbook's
        update after every episode
    :param nonfinite_rewards: what a NaN or infinite reward from the env does: "raise" (default; a ValueError that
        names the env, state, action and step, before anything of that episode is learnt) or "skip" (its episode is
        not learnt from, with a warning the first time)
    :param policy_kwargs: extra arguments of the policy (`q_init`: initial Q value)
    :param stats_window_size: episodes averaged for the rollout/ logs
    :param tensorboard_log: tensorboard log folder (None: no tensorboard)
    :param verbose: 0 silent, 1 logs
    :param seed: seed of every random generator involved (env, exploration)
    :param device: the tables live on the CPU; "cpu" or "auto"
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
        first_visit: bool = True,
        alpha: float | None = None,
        recency: int | str = "auto",
        epsilon: float | Callable[[float], float] = 0.0,
        switch_margin: float = 0.0,
        learn_from_truncated: bool = True,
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
        self.alpha, self.recency = alpha, recency
        self.epsilon = epsilon
        self.switch_margin = switch_margin
        self.exploring_starts = exploring_starts
        super().__init__(
            policy=policy,
            env=env,
            gamma=gamma,
            first_visit=first_visit,
            learn_from_truncated=learn_from_truncated,
            max_episode_steps=max_episode_steps,
            episodes_per_update=episodes_per_update,
            nonfinite_rewards=nonfinite_rewards,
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
        self.alpha, self.recency = check_averaging(self.alpha, self.recency, auto_ok=True)
        self.switch_margin = check_non_negative("switch_margin", self.switch_margin)
        self.exploring_starts = check_flag("exploring_starts", self.exploring_starts)
        self._sync_exploration()

    def _sync_exploration(self) -> None:
        self.epsilon = check_epsilon(self.epsilon)
        progress = getattr(self, "_current_progress_remaining", 1.0)
        self.exploration_rate = float(self.epsilon(progress) if callable(self.epsilon) else self.epsilon)
        if isinstance(getattr(self, "policy", None), TabularPolicy):
            self.policy.epsilon = self.exploration_rate

    @property
    def recency_in_use(self) -> int:
        """The recency exponent the weights use: `recency`, or what "auto" makes of this env's state-action pairs."""
        if self.recency == "auto":
            return auto_recency(self.n_states * self.n_actions)
        return int(self.recency)

    def _setup_model(self) -> None:
        self._setup_common()
        self.policy = self.policy_class(self.observation_space, self.action_space, **self.policy_kwargs)
        self.policy = self.policy.to(self.device)
        self.policy.seed(policy_stream(self.seed if self.seed is not None else global_seed()))
        self.policy.epsilon = float(self.exploration_rate)
        self.policy.greedy[:] = random_actions(self._rng, self.n_states, self.n_actions)
        self._bind_tables()

    def _bind_tables(self) -> None:
        self._reset_random_block()
        self._q = self.policy.q_values
        self._n = self.policy.counts
        self._greedy = self.policy.greedy
        self._w_flat = self.policy.weights.reshape(-1)
        self._q_flat = self._q.reshape(-1)
        self._n_flat = self._n.reshape(-1)

    def set_parameters(self, *args: Any, **kwargs: Any) -> None:
        super().set_parameters(*args, **kwargs)
        self._bind_tables()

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
        return np.where(explore, random_actions, actions)

    def _train(self, batch: EpisodeBatch) -> None:
        """Evaluate the batch's returns into Q, then make the policy greedy in the states they touched."""
        returns = discounted_returns(batch.rewards, self.gamma)
        keys = batch.states * self.n_actions + batch.actions
        mask = first_visit_mask(keys, batch.valid) if self.first_visit else batch.valid
        weight = self._clock.weight(self._clock_time(), [self._w_flat])
        touched = accumulate(self._q_flat, self._w_flat, self._n_flat, keys[mask], returns[mask], self.alpha, weight)
        self._improve(np.unique(touched // self.n_actions))

    def _clock_time(self) -> float:
        """The time of the recency weights: the episodes seen, t, slowed to t / (1 + t / H) so that it levels off
        at H = RECENCY_LEVEL_OFF_PER_PAIR x (state-action pairs) / recency. Early on the weights tau**recency keep
        about the last t / recency episodes; that window grows as t * (1 + t / H) / recency and spans the whole run
        from t = (recency - 1) * H, 300 to 600 episodes per pair whatever the recency: from then on every new return
        weighs about the same, as in a plain sample average, so the estimates' noise keeps falling as 1/n and a
        policy that has settled stops flickering between near-equal actions."""
        t = float(max(self._episodes_seen, 1))
        horizon = RECENCY_LEVEL_OFF_PER_PAIR * self.n_states * self.n_actions / max(self.recency_in_use, 1)
        return t / (1.0 + t / horizon)

    def _improve(self, states: np.ndarray) -> None:
        """Make the policy greedy in `states` (see `greedy_update`: exact ties are broken at random, seeded)."""
        switch, new = greedy_update(self._q[states], self._greedy[states], self.switch_margin, self._rng)
        self._greedy[states[switch]] = new
        self._last_update_changes = int(switch.sum())

    def _record_train_stats(self) -> None:
        self.logger.record("train/states_visited", int(self.visited.sum()))
        self.logger.record("train/pairs_visited", int(np.count_nonzero(self._n)))
        self.logger.record("train/policy_changes", self._last_update_changes)
        if callable(self.epsilon) or self.exploration_rate > 0:
            self.logger.record("train/exploration_rate", float(self.exploration_rate))
