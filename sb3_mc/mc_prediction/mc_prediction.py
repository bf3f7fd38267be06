"""`MonteCarloPrediction`: the value of a given policy from the returns it earns, on- or off-policy.

On-policy (Sutton & Barto 5.1) the evaluated policy acts; off-policy (5.5-5.9) a behaviour policy acts and
importance sampling corrects its returns towards the evaluated (target) policy.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, ClassVar, cast

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv

from envs.checks import check_flag
from sb3_mc.common.averaging import accumulate
from sb3_mc.common.episode_log import EpisodeBatch
from sb3_mc.common.hyperparameters import HyperparameterError, check_alpha
from sb3_mc.common.importance_sampling import ESTIMATORS, WEIGHTED_ESTIMATORS, importance_samples, weighted_average
from sb3_mc.common.policy_probabilities import (
    ActionProbabilities,
    ImportanceRatios,
    action_probabilities,
    check_action_array,
)
from sb3_mc.common.returns import discounted_returns, first_visit_mask
from sb3_mc.common.tabular_algorithm import TabularMonteCarlo
from sb3_mc.mc_prediction.value_table_policy import ValueTablePolicy

TargetPolicy = np.ndarray | Callable[[Any], Any] | Any
BehaviourPolicy = str | np.ndarray | Callable[[Any], Any] | Any

# Uniform numbers for the behaviour policy's actions are drawn this many steps at a time (one generator call).
_DRAW_BLOCK = 256


class MonteCarloPrediction(TabularMonteCarlo):
    """First- or every-visit Monte Carlo prediction: V of a fixed policy, averaged from returns, on- or off-policy.

    The policy to evaluate is an array of actions (one per state index), an (n_states, n_actions) array of
    action probabilities, a callable from one observation to an action (it may be stochastic), or an SB3
    model (anything with `predict`). States that no episode has visited have no estimate: `values` reports
    them as NaN, `visit_counts` as 0.

    Off-policy (`behaviour_policy` given) the behaviour policy acts and the policy given first is the target
    whose values are estimated (Sutton & Barto 5.5). Each return is weighted by the importance ratio
    W = prod pi(A_k|S_k) / b(A_k|S_k) of the rest of its episode, for a whole batch of episodes at once. The
    behaviour gives probabilities: "uniform", an (n_states, n_actions) array, a callable from one
    observation to the n_actions probabilities of its state (called once per state and learn), a
    `MonteCarloControl` (epsilon-soft over its greedy actions, as they are when `learn` starts) or an SB3
    model with a categorical distribution (PPO, A2C; a DQN has none and is refused). It must cover the
    target: b(a|s) > 0 wherever pi(a|s) > 0 (arrays are checked for every state at construction, callables
    and models for each state when first met; a ValueError names the states and actions). The target is
    then an array of actions or of probabilities, a model (its deterministic action with
    `deterministic=True`, else its distribution), or a callable returning actions: with `deterministic=True`
    the one-hot policy of its actions (asked once per state and learn), with False refused (it gives no
    probabilities). Arrays and "uniform" are saved with the model; a callable or a model is not: give it back
    with `MonteCarloPrediction.load(path, env, behaviour_policy=...)`. `importance_sampling` chooses the estimator:

    - "weighted" (default): V = sum W G / sum W, kept as V(s) and the cumulative weight C(s) with
      V += W / C (G - V). Biased (towards the behaviour's values) early on, but its variance is bounded by the
      returns': far lower error for the first hundreds of episodes (Figure 5.3), and exactly right where
      ordinary sampling never settles (Example 5.5, infinite variance). A state only reached by episodes
      whose ratio is 0 has no estimate yet (`values` NaN, `visited` False), however often it was visited.
    - "ordinary": V = mean of W G over the visits (`visit_counts`). Unbiased, but of high (even infinite)
      variance when the ratios vary a lot; the mean of zero-weight returns is a value (0), not a missing one.
      A constant `alpha` applies to it (and to the two estimators below), not to the weighted ones.
    - "per_decision" (5.9): the mean of G~_t = rho_t (R_{t+1} + gamma G~_{t+1}): each reward weighted only by
      the ratios before it. Unbiased as "ordinary" and never worse; it helps when rewards come during the
      episode, not only at its end (with a single final reward, as in Blackjack, it equals "ordinary").
    - "discounting_aware" (5.8, weighted form) and "discounting_aware_ordinary": for gamma < 1, each flat
      partial return is weighted by the ratios up to its horizon only, so that a discount that has all but
      ended an episode stops its later ratios from adding variance. With gamma = 1 they equal "weighted"
      and "ordinary" exactly (allowed, so that a sweep over gamma needs no special case).

    :param policy: the policy to evaluate: an array of actions or of probabilities, a callable or a model
    :param env: a Gymnasium env, an env id or a VecEnv with tabular spaces
    :param gamma: discount factor in (0, 1]
    :param first_visit: average only the return after each state's first visit per episode (False: every visit)
    :param exploring_starts: start episodes in random states, so that every state gets an estimate
    :param alpha: None for sample averages, or a constant step size in (0, 1]
    :param recency: with alpha=None, returns weigh tau**recency on the recency clock (see `sb3_mc.common.averaging`)
    :param recency_horizon: episodes at which the recency clock levels off: None (never), "auto" or a number
    :param deterministic: evaluate an SB3 model's deterministic policy (True) or its action distribution (False)
    :param behaviour_policy: None (on-policy), or the policy that acts off-policy (see above)
    :param importance_sampling: the off-policy estimator, one of `ESTIMATORS` (see above); unused on-policy
    :param learn_from_truncated: learn from episodes cut by a time limit, as if they had ended there
    :param max_episode_steps: learn from a running episode as truncated after this many steps ("auto", int, None)
    :param episodes_per_update: learn once this many episodes have finished; None: as `MonteCarloControl`
    :param nonfinite_rewards: what a NaN or infinite reward does: "raise" or "skip" (its episode)
    :param stats_window_size: episodes averaged for the rollout/ logs
    :param tensorboard_log: tensorboard log folder (None: no tensorboard)
    :param verbose: 0 silent, 1 info, 2 debug
    :param seed: seed of the env and of the sampled actions
    :param device: "cpu" or "auto" (the tables live on the CPU)
    :param _init_setup_model: build the tables at construction (False when loading)
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"ValueTablePolicy": ValueTablePolicy}
    policy: ValueTablePolicy
    policy_class: type[ValueTablePolicy]
    _draws: np.ndarray | None  # a block of uniform numbers, one row a step (None: draw one)

    def __init__(
        self,
        policy: TargetPolicy,
        env: GymEnv | str | None,
        gamma: float = 1.0,
        first_visit: bool = True,
        exploring_starts: bool = False,
        alpha: float | None = None,
        recency: int | str = 0,
        recency_horizon: float | str | None = None,
        deterministic: bool = True,
        behaviour_policy: BehaviourPolicy | None = None,
        importance_sampling: str = "weighted",
        learn_from_truncated: bool = True,
        max_episode_steps: int | str | None = "auto",
        episodes_per_update: int | None = None,
        nonfinite_rewards: str = "raise",
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: str = "cpu",
        _init_setup_model: bool = True,
    ) -> None:
        loading = isinstance(policy, type) and issubclass(policy, BasePolicy)
        if not loading and not (
            isinstance(policy, (np.ndarray, list, tuple)) or callable(policy) or hasattr(policy, "predict")
        ):
            raise ValueError(
                f"policy must be an array of actions per state, a callable from observation to action or a model "
                f"with predict(), got {type(policy).__name__}"
            )
        self.target_policy = None if loading else policy
        self.alpha = alpha
        self.exploring_starts = exploring_starts
        self.deterministic = deterministic
        self.behaviour_policy = behaviour_policy
        self.importance_sampling = importance_sampling
        self.off_policy = behaviour_policy is not None
        super().__init__(
            policy=ValueTablePolicy,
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
            policy_kwargs=None,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            verbose=verbose,
            seed=seed,
            device=device,
            _init_setup_model=_init_setup_model,
        )
        self._table: np.ndarray | None = None
        if _init_setup_model:
            self._setup_model()

    def _check_hyperparameters(self) -> None:
        super()._check_hyperparameters()
        self.alpha = check_alpha(self.alpha)
        self.exploring_starts = check_flag(self.exploring_starts, "exploring_starts")
        self.deterministic = check_flag(self.deterministic, "deterministic")
        self._check_importance_sampling()

    def _check_importance_sampling(self) -> None:
        """The estimator is known; a weighted one has no constant step size; the tables stay of one kind."""
        estimator = self.importance_sampling
        if not isinstance(estimator, str) or estimator not in ESTIMATORS:
            raise HyperparameterError(
                f"importance_sampling must be one of {', '.join(map(repr, ESTIMATORS))}, got {estimator!r}"
            )
        if not getattr(self, "off_policy", False):
            return
        if self.alpha is not None and estimator in WEIGHTED_ESTIMATORS:
            raise HyperparameterError(
                f"alpha={self.alpha} is a constant step size for means; importance_sampling={estimator!r} is a ratio "
                "of sums (V = sum W G / sum W) and has none: use alpha=None, or importance_sampling='ordinary'"
            )
        kind = self._kind_of(estimator)
        held = getattr(self, "_tables_hold", None)
        if held is not None and held != kind:
            raise HyperparameterError(
                f"the value tables hold {held} estimates, which importance_sampling={estimator!r} cannot continue "
                "(a mean of weighted returns and a ratio of sums are kept differently): keep the estimator, or "
                "start a new model"
            )

    @staticmethod
    def _kind_of(estimator: str) -> str:
        return "weighted (ratio of sums)" if estimator in WEIGHTED_ESTIMATORS else "ordinary (mean)"

    def _check_target(self, target: TargetPolicy) -> np.ndarray | None:
        """An action array is checked against the spaces (ValueError); callables and models are used as they are."""
        if target is None or not isinstance(target, (np.ndarray, list, tuple)):
            return None
        table = np.asarray(target)
        if table.ndim == 2:
            return None  # action probabilities: checked by `action_probabilities`
        assert isinstance(self.action_space, spaces.Discrete)  # SB3 took only a Discrete one
        n, start = int(self.action_space.n), int(self.action_space.start)
        return check_action_array(table, self.n_states, n, start, "the policy array")

    def _setup_model(self) -> None:
        self.off_policy = bool(self.off_policy) or self.behaviour_policy is not None
        self._setup_common()
        self.policy = self.policy_class(self.observation_space, self.action_space).to(self.device)
        self._table = self._check_target(self.target_policy)
        self._target_probs: ActionProbabilities | None = None
        self._behaviour: ActionProbabilities | None = None
        self._ratios: ImportanceRatios | None = None
        self._draws, self._draw_row = None, _DRAW_BLOCK
        if self.off_policy:
            self._setup_off_policy()
        elif isinstance(self.target_policy, (np.ndarray, list, tuple)) and np.ndim(self.target_policy) == 2:
            self._target_probs = self._probabilities(self.target_policy, "the policy")
        self._bind_tables()

    def _probabilities(self, policy: Any, what: str, deterministic: bool = False) -> ActionProbabilities:
        return action_probabilities(
            policy,
            self.indexer,
            self.n_actions,
            self._action_start,
            what=what,
            deterministic=deterministic,
            callables=what == "behaviour_policy",
        )

    def _setup_off_policy(self) -> None:
        """The behaviour's and the target's probabilities and their ratios (coverage checked where known)."""
        if self.target_policy is not None:
            self._target_probs = self._probabilities(self.target_policy, "the target policy", self.deterministic)
        if self.behaviour_policy is not None:
            self._behaviour = self._probabilities(self.behaviour_policy, "behaviour_policy")
        if self._target_probs is not None and self._behaviour is not None:
            self._ratios = ImportanceRatios(self._target_probs, self._behaviour)

    def _bind_tables(self) -> None:
        self._v = self.policy.values
        self._w = self.policy.weights
        self._n = self.policy.counts

    def set_parameters(self, *args: Any, **kwargs: Any) -> None:
        super().set_parameters(*args, **kwargs)
        self._bind_tables()

    def set_random_seed(self, seed: int | None = None) -> None:
        """The base's reseeding, and a generator of the sampled actions' own, spawned from the algorithm's.

        Both are apart from `default_rng(seed)`, the native VecEnvs' generator for the same seed (see
        `algorithm_stream`): drawn from the same stream, the actions' uniform numbers would be the env's own (a grid
        world's slips, a deck's cards) step for step, which biases every estimate.
        """
        super().set_random_seed(seed)
        seed_seq = cast(np.random.SeedSequence, self._rng.bit_generator.seed_seq)  # default_rng made one
        self._action_rng = np.random.default_rng(seed_seq.spawn(1)[0])  # draws none of _rng
        self._draws, self._draw_row = None, _DRAW_BLOCK

    def _excluded_save_params(self) -> list[str]:
        derived = ["_table", "_target_probs", "_behaviour", "_ratios", "_draws", "_action_rng", "_v", "_w", "_n"]
        excluded = [*super()._excluded_save_params(), *derived]
        if not isinstance(self.target_policy, (np.ndarray, list, tuple)):
            excluded.append("target_policy")
        if not isinstance(self.behaviour_policy, (np.ndarray, list, tuple, str)):
            excluded.append("behaviour_policy")
        return excluded

    # --------------------------------------------------------------------------------- estimates
    @property
    def values(self) -> np.ndarray:
        """V(s) estimates, (n_states,) float64, NaN where the state has no estimate (see `visited`; a copy)."""
        values = self._v.copy()
        values[~self.visited] = np.nan
        return values

    @property
    def visit_counts(self) -> np.ndarray:
        """Returns averaged into each V(s), (n_states,) int64, zero-weight ones of off-policy too; a view."""
        return self.policy.counts

    @property
    def return_weights(self) -> np.ndarray:
        """The total weight behind each V(s), (n_states,) float64; a view.

        On-policy and for the mean estimators, the (recency-weighted) number of returns; for "weighted" and
        "discounting_aware", the cumulative importance weight C(s).
        """
        return self.policy.weights

    @property
    def visited(self) -> np.ndarray:
        """Whether the state has an estimate, (n_states,) bool: elsewhere `values` is NaN.

        A state any return has reached; with a weighted estimator, one that a return of positive weight has.
        """
        if self.off_policy and self.importance_sampling in WEIGHTED_ESTIMATORS:
            return self.policy.weights > 0
        return self.policy.counts > 0

    # ----------------------------------------------------------------------------------- acting
    def _actions_for(self, obs: Any, states: np.ndarray) -> np.ndarray:
        """The evaluated policy's actions (env values, action-space start included) for a batch."""
        if self._table is not None:
            return self._table[states]
        if self._target_probs is not None and not hasattr(self.target_policy, "predict"):
            return self._target_probs.sample(states, self._uniforms(states.size)) + self._action_start
        target = self.target_policy
        if target is None:
            raise ValueError(
                "this MonteCarloPrediction has no policy to follow: a loaded model gets it back with "
                "MonteCarloPrediction.load(path, env, target_policy=...)"
            )
        if hasattr(target, "predict"):
            actions, _ = target.predict(obs, deterministic=self.deterministic)
            return self._checked_actions(np.asarray(actions).reshape(-1), states, "the policy's predict()")
        observation = self.indexer.observation
        policy = cast(Callable[[Any], Any], target)  # arrays were answered above: a callable is left
        answers = [policy(observation(s)) for s in states.tolist()]
        return self._checked_actions(answers, states, "the policy")

    def _checked_actions(self, actions: Any, states: np.ndarray, source: str) -> np.ndarray:
        """The actions a policy gave, as int64, if each is an action of the action space; ValueError otherwise."""
        assert isinstance(self.action_space, spaces.Discrete)  # SB3 took only a Discrete one
        n, start = int(self.action_space.n), int(self.action_space.start)
        array = np.asarray(actions)  # a None among them makes an object array, refused below
        if array.dtype.kind in "iu" and array.shape == states.shape and np.all((array >= start) & (array < start + n)):
            return array.astype(np.int64, copy=False)
        for action, state in zip(actions, states.tolist(), strict=True):
            valid = isinstance(action, (int, np.integer)) and not isinstance(action, (bool, np.bool_))
            if not valid or not start <= int(action) < start + n:
                raise ValueError(
                    f"{source} returned {action!r} for the observation {self.indexer.observation(state)!r}: it must "
                    f"return an action of {self.action_space} (an integer from {start} to {start + n - 1})"
                )
        return np.asarray(actions, dtype=np.int64)

    def predict(
        self,
        observation: Any,
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """The evaluated policy's action: shape `()` for one observation, `(n,)` for a batch."""
        states, vectorized = self.indexer.index(observation)
        obs = observation if vectorized else [observation]
        if hasattr(self.target_policy, "predict") and self._table is None:
            actions, _ = cast(Any, self.target_policy).predict(observation, deterministic=self.deterministic)
            return np.asarray(actions), state
        if deterministic and self._table is None and self._target_probs is not None:
            actions = self._target_probs.most_likely(states) + self._action_start
        else:
            actions = self._actions_for(obs, states)
        return (actions, state) if vectorized else (actions.reshape(()), state)

    # ---------------------------------------------------------------------------------- learning
    def _uniforms(self, n: int) -> np.ndarray:
        """n uniform numbers in [0, 1) for this step, from blocks of `_DRAW_BLOCK` steps drawn at once."""
        if self._draw_row >= _DRAW_BLOCK or self._draws is None or self._draws.shape[1] != n:
            self._draws, self._draw_row = self._action_rng.random((_DRAW_BLOCK, n)), 0
        row = self._draws[self._draw_row]
        self._draw_row += 1
        return row

    def _on_learn_start(self) -> None:
        states = self.indexer.index_batch(self._last_obs)
        if not self.off_policy:
            self._actions_for(self._last_obs, states)
            return
        if self._ratios is None:
            missing = "behaviour_policy" if self._behaviour is None else "target_policy"
            raise ValueError(
                f"this off-policy MonteCarloPrediction has no {missing} (callables and models are not saved): a "
                f"loaded model gets it back with MonteCarloPrediction.load(path, env, {missing}=...)"
            )
        self._ratios.refresh()  # models may have changed since the last learn
        self._ratios.ensure(states)

    def _select_actions(self, states: np.ndarray, at_start: np.ndarray) -> np.ndarray:
        if self.off_policy:
            assert self._ratios is not None and self._behaviour is not None  # _on_learn_start made sure
            self._ratios.ensure(states)
            return self._behaviour.sample(states, self._uniforms(states.size))
        return self._actions_for(self._last_obs, states) - self._action_start

    def _train(self, batch: EpisodeBatch) -> None:
        if self.off_policy:
            self._train_off_policy(batch)
            return
        returns = discounted_returns(batch.rewards, self.gamma)
        mask = first_visit_mask(batch.states, batch.valid) if self.first_visit else batch.valid
        weight = self._recency_weight([self._w])
        accumulate(self._v, self._w, self._n, batch.states[mask], returns[mask], self.alpha, weight)

    def _train_off_policy(self, batch: EpisodeBatch) -> None:
        """Importance-sampled returns of the whole batch at once, averaged into V by the chosen estimator."""
        assert self._ratios is not None  # _on_learn_start made sure
        ratios = self._ratios.of(batch.states, batch.actions, batch.valid)
        weights, weighted_returns = importance_samples(batch.rewards, ratios, self.gamma, self.importance_sampling)
        mask = first_visit_mask(batch.states, batch.valid) if self.first_visit else batch.valid
        keys, weights, weighted_returns = batch.states[mask], weights[mask], weighted_returns[mask]
        if not (np.isfinite(weights).all() and np.isfinite(weighted_returns).all()):
            raise ValueError(
                "an importance weight overflowed (the longest episode of the batch has "
                f"{int(batch.lengths.max())} steps): the ratios pi/b of an episode's steps multiply beyond float64's "
                "range; nothing of this batch was learnt. Use a behaviour policy closer to the target, or shorter "
                "episodes (max_episode_steps)"
            )
        weight = self._recency_weight([self._w])
        if self.importance_sampling in WEIGHTED_ESTIMATORS:
            weighted_average(self._v, self._w, self._n, keys, weight * weights, weight * weighted_returns)
        else:
            accumulate(self._v, self._w, self._n, keys, weighted_returns, self.alpha, weight)
        self._tables_hold = self._kind_of(self.importance_sampling)

    def _record_train_stats(self) -> None:
        visited = self.visited
        self.logger.record("train/states_visited", int(np.count_nonzero(visited)))
        if visited.any():
            self.logger.record("train/mean_value", float(np.mean(self._v[visited])))
