"""`OffPolicyMonteCarloControl`: off-policy Monte Carlo control by weighted importance sampling (Sutton & Barto 5.7)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, ClassVar, cast

import numpy as np
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv

from envs.checks import check_flag
from sb3_mc.common.episode_log import EpisodeBatch
from sb3_mc.common.hyperparameters import HyperparameterError, check_unit_interval
from sb3_mc.common.probability_tables import check_behaviour, cumulative_by_action, epsilon_greedy, sample_actions
from sb3_mc.common.q_tables import QTableViews
from sb3_mc.common.returns import discounted_returns, first_visit_mask, sorted_unique
from sb3_mc.common.tabular_algorithm import TabularMonteCarlo
from sb3_mc.mc_control.tabular_policy import TabularPolicy
from sb3_mc.off_policy_control.behaviour_log import BehaviourBatch, BehaviourLog
from sb3_mc.off_policy_control.weights import greedy_steps, importance_weights, tail_mask, weighted_update

#: epsilon of the default "epsilon_greedy" behaviour.
DEFAULT_EPSILON = 0.1


class OffPolicyMonteCarloControl(QTableViews, TabularMonteCarlo):
    """Off-policy Monte Carlo control: a greedy target policy learnt from the episodes of a soft behaviour policy.

    As Sutton & Barto's section 5.7: every finished episode's returns are averaged into Q by weighted importance
    sampling, C(s, a) += W, Q(s, a) += W / C(s, a) (G - Q(s, a)), over the tail of the episode after the last
    action the greedy policy would not have taken (that step included), W the product of 1 / b(A_k|S_k) over the
    later steps. A batch of episodes that ended together is learnt from at once, in array operations
    (`sb3_mc.off_policy_control.weights`). The target of a batch is the greedy table (`greedy_policy`) as it is
    when the batch is learnt, improved after every batch in the states it touched (exact ties broken at random,
    seeded): with one episode per batch and `recency=0`, the textbook's algorithm with pi improved at the end of
    each episode. The behaviour probabilities are those the actions were taken with, recorded at acting time
    (`BehaviourLog`), since an epsilon-greedy behaviour follows a greedy table that changes while episodes run.

    :param policy: "TabularPolicy" (or the class): Q, the cumulative weights C and the counts
    :param env: a Gymnasium env, an env id or a VecEnv with tabular spaces
    :param behaviour: the soft policy that acts: "epsilon_greedy" (around the current greedy policy), "uniform", or
        an (n_states, n_actions) array of probabilities, each > 0, rows summing to 1
    :param epsilon: with behaviour="epsilon_greedy", the probability of a random action, in (0, 1], or an SB3
        schedule; None means 0.1; refused with the other behaviours (`predict(deterministic=False)` uses it too)
    :param gamma: discount factor in (0, 1]
    :param exploring_starts: make the first action of every episode uniformly random (not needed: the behaviour
        is soft; an env id is made with random start states)
    :param first_visit: learn only from each state-action pair's first visit per episode (if it lies in the tail);
        False: every visit, as the textbook
    :param recency: each return's weight W is also multiplied by tau**recency on the recency clock: an integer
        0-20 (0: the textbook's weighted average) or "auto" (see `sb3_mc.common.averaging`)
    :param recency_horizon: episodes at which the recency clock levels off: None (never), "auto" or a number
    :param learn_from_truncated: learn from episodes cut by a time limit, as if they had ended there
    :param max_episode_steps: learn from a running episode as truncated after this many steps and start anew:
        "auto" (only in envs without a time limit, after 2 steps per state, at least 100), an integer, or None
    :param episodes_per_update: learn once this many episodes have finished; None: as `MonteCarloControl`
    :param nonfinite_rewards: what a NaN or infinite reward does: "raise" or "skip" (its episode)
    :param policy_kwargs: extra arguments of the policy (`q_init`: the initial Q value)
    :param stats_window_size: episodes averaged for the rollout/ logs
    :param tensorboard_log: tensorboard log folder (None: no tensorboard)
    :param verbose: 0 silent, 1 info, 2 debug
    :param seed: seed of every random generator involved (env, behaviour, tie breaks)
    :param device: "cpu" or "auto" (the tables live on the CPU)
    :param _init_setup_model: build the tables at construction (False when loading)
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"TabularPolicy": TabularPolicy}
    log_class = BehaviourLog  # the steps carry the probability each action was taken with
    policy: TabularPolicy
    exploration_rate: float | None  # epsilon-greedy's epsilon now; None for the other behaviours

    def __init__(
        self,
        policy: str | type[TabularPolicy],
        env: GymEnv | str | None,
        behaviour: str | np.ndarray = "epsilon_greedy",
        epsilon: float | Callable[[float], float] | None = None,
        gamma: float = 1.0,
        exploring_starts: bool = False,
        first_visit: bool = False,
        recency: int | str = 1,
        recency_horizon: float | str | None = None,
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
        self.behaviour = behaviour
        self.epsilon = epsilon
        self.exploring_starts = exploring_starts
        self._reset_batch_stats()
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

    # ------------------------------------------------------------------------------------- set-up
    def _check_hyperparameters(self) -> None:
        super()._check_hyperparameters()
        self.behaviour = check_behaviour(self.behaviour, getattr(self, "n_states", None), getattr(self, "n_actions", 0))
        self.exploring_starts = check_flag(self.exploring_starts, "exploring_starts")
        if isinstance(self.behaviour, str) and self.behaviour == "epsilon_greedy":
            if callable(self.epsilon):
                for progress in (1.0, 0.5, 0.0):
                    self._epsilon_at(progress)
            self.exploration_rate = self._epsilon_at(getattr(self, "_current_progress_remaining", 1.0))
        elif self.epsilon is not None:
            raise HyperparameterError(
                f"epsilon is for behaviour='epsilon_greedy'; behaviour={self._behaviour_name()} takes none, got "
                f"epsilon={self.epsilon!r}"
            )
        else:
            self.exploration_rate = None
        self._cdf = cumulative_by_action(self.behaviour) if isinstance(self.behaviour, np.ndarray) else None
        if isinstance(getattr(self, "policy", None), TabularPolicy):
            self.policy.epsilon = self._predict_epsilon()

    def _sync_exploration(self) -> None:
        if isinstance(self.behaviour, str) and self.behaviour == "epsilon_greedy":
            self.exploration_rate = self._epsilon_at(getattr(self, "_current_progress_remaining", 1.0))
        self.policy.epsilon = self._predict_epsilon()

    def _behaviour_name(self) -> str:
        return repr(self.behaviour) if isinstance(self.behaviour, str) else "<array>"

    def _epsilon_at(self, progress_remaining: float) -> float:
        """epsilon-greedy's epsilon now; a value outside (0, 1] is refused, naming the schedule if there is one."""
        if self.epsilon is None:
            return DEFAULT_EPSILON
        if callable(self.epsilon):
            name = f"epsilon schedule at progress_remaining={progress_remaining:g}"
            return check_unit_interval(name, self.epsilon(progress_remaining), low_open=True)
        return check_unit_interval("epsilon", self.epsilon, low_open=True)

    def _predict_epsilon(self) -> float:
        """`predict(deterministic=False)` follows an epsilon-greedy behaviour; with the others it is greedy."""
        return float(self.exploration_rate) if self.exploration_rate is not None else 0.0

    def _setup_model(self) -> None:
        self._setup_common()
        self.behaviour = check_behaviour(self.behaviour, self.n_states, self.n_actions)
        self._setup_q_tables(self._predict_epsilon())

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "_cdf"]

    @classmethod
    def load(cls, path: Any, env: GymEnv | None = None, device: str = "auto", **kwargs: Any) -> Any:  # type: ignore[override]
        """The base's load (which refuses a file another algorithm marked as its own), and a file with no mark
        (saved before models were marked) is refused too: MonteCarloControl's tables look the same."""
        model = super().load(path, env=env, device=device, **kwargs)
        if getattr(model, "_saved_by", None) != cls.__name__:
            raise ValueError(f"{path} was not saved by an {cls.__name__}")
        return model

    def _resume_running_episodes(self) -> None:
        running = self.__dict__.get("_running_episodes")
        if running is not None and "behaviour" not in running:
            # running episodes without their behaviour probabilities cannot be learnt from: start afresh
            del self.__dict__["_running_episodes"]
            self._log, self._last_obs = None, None
            return
        super()._resume_running_episodes()  # a `BehaviourLog` (log_class), probabilities included

    # --------------------------------------------------------------------------- the tables, in numpy
    @property
    def cumulative_weights(self) -> np.ndarray:
        """C(s, a): the sum of the importance weights of the returns averaged into Q(s, a); a view."""
        return self.policy.weights

    # ----------------------------------------------------------------------------------- acting
    def _select_actions(self, states: np.ndarray, at_start: np.ndarray) -> np.ndarray:
        """The behaviour's actions; their probabilities are staged in the log for the step about to be taken."""
        uniform, random = self._random_block(states.size)
        if isinstance(self._cdf, np.ndarray):
            actions = sample_actions(self._cdf, states, uniform)
            probabilities = cast(np.ndarray, self.behaviour)[states, actions]  # an array: it has a _cdf
        elif self.behaviour == "uniform":
            actions, probabilities = random, np.full(states.size, 1.0 / self.n_actions)
        else:
            if callable(self.epsilon):
                self.exploration_rate = self._epsilon_at(self._current_progress_remaining)
                self.policy.epsilon = self.exploration_rate
            epsilon = cast(float, self.exploration_rate)  # epsilon-greedy: a number (see _check_hyperparameters)
            actions, probabilities = epsilon_greedy(self._greedy[states], random, uniform, epsilon, self.n_actions)
        if self.exploring_starts and at_start.any():
            actions = np.where(at_start, random, actions)
            probabilities = np.where(at_start, 1.0 / self.n_actions, probabilities)
        cast(BehaviourLog, self._log).stage(probabilities)  # the log is a BehaviourLog (log_class) whenever learn acts
        return actions

    # ----------------------------------------------------------------------------------- learning
    def _train(self, batch: EpisodeBatch) -> None:
        """Weighted importance sampling of the batch's episode tails into Q and C, then greedy improvement."""
        if not isinstance(batch, BehaviourBatch):
            raise TypeError("OffPolicyMonteCarloControl learns from BehaviourBatch (episodes with their behaviour)")
        n_actions = self.n_actions
        keys = batch.states * n_actions + batch.actions
        used = tail_mask(greedy_steps(self._greedy, batch.states, batch.actions), batch.valid)
        if self.first_visit:
            used &= first_visit_mask(keys, batch.valid)
        weights = importance_weights(batch.behaviour)
        returns = discounted_returns(batch.rewards, self.gamma)
        order = used.T[:, ::-1]  # episode by episode, each backwards in time: the textbook's order
        keys, weights, returns = keys.T[:, ::-1][order], weights.T[:, ::-1][order], returns.T[:, ::-1][order]
        if not np.isfinite(weights).all():
            raise ValueError(
                "an importance weight overflowed: a greedy tail of an episode is too long for the behaviour's "
                "probabilities (W multiplies 1 / b over every step of it); use a behaviour closer to the greedy "
                "policy (epsilon_greedy) or a time limit"
            )
        self._steps_seen += int(batch.lengths.sum())
        self._steps_used += int(keys.size)
        self._weight_sum += float(weights.sum())
        if self.recency_in_use:
            weights = weights * self._recency_weight([self._w_flat])
        touched = weighted_update(self._q_flat, self._w_flat, self._n_flat, keys, weights, returns)
        self._improve(sorted_unique(touched // n_actions))

    # ------------------------------------------------------------------------------------- logging
    def _reset_batch_stats(self) -> None:
        self._steps_seen = self._steps_used = 0
        self._weight_sum = 0.0

    def _record_train_stats(self) -> None:
        """Besides the tables' figures: the share of the steps learnt from (the greedy tails) and their mean
        importance weight, both since the last record."""
        self.logger.record("train/states_visited", int(self.visited.sum()))
        self.logger.record("train/pairs_visited", int(np.count_nonzero(self.policy.counts)))
        self.logger.record("train/policy_changes", self._last_update_changes)
        if self._steps_seen:
            self.logger.record("train/used_step_share", self._steps_used / self._steps_seen)
        if self._steps_used:
            self.logger.record("train/mean_weight", self._weight_sum / self._steps_used)
        if self.exploration_rate is not None:
            self.logger.record("train/exploration_rate", float(self.exploration_rate))
        self._reset_batch_stats()
