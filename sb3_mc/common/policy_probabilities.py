"""Where the action probabilities of tabular policies come from, for off-policy Monte Carlo.

Importance sampling needs pi(a|s) and b(a|s), not sampled actions. `action_probabilities` turns what a user
gives into an `ActionProbabilities`, which answers for whole batches of state indices (0-based actions):

- "uniform": every action with probability 1 / n_actions (no table);
- an (n_states, n_actions) array of probabilities (rows finite, non-negative, summing to 1);
- an (n_states,) array of actions (env values, action-space start included): a deterministic policy;
- a callable from one observation to the n_actions probabilities of that state (for a deterministic target: a
  callable from one observation to its action, read as the one-hot policy of those actions);
- an SB3 model: this repo's `MonteCarloControl` (epsilon-soft over its greedy actions, read from its tables at
  every `refresh`), a model whose policy has `get_distribution` with a categorical distribution (PPO, A2C),
  or, for a deterministic target only, any model with `predict` (its deterministic action).

Rows of callables and models are computed on demand, once per state, and kept until `refresh` (the
algorithm refreshes at the start of every `learn`): the policy must stay the same while it acts.
`ImportanceRatios` pairs a target and a behaviour policy into the table rho(s, a) = pi(a|s) / b(a|s),
refusing (ValueError naming the states and actions) a behaviour that does not cover the target.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from envs.memory import check_fits
from sb3_mc.common.probability_tables import check_probability_table, cumulative_by_action, sample_actions
from sb3_mc.common.tabular_spaces import StateIndexer
from sb3_mc.common.user_warnings import warn

__all__ = [
    "ActionProbabilities",
    "ImportanceRatios",
    "action_probabilities",
    "check_probability_rows",
    "observations_of",
]

_SHOWN = 3  # states named in an error message


def check_table_fits(what: str, n_states: int, n_actions: int) -> None:
    """Refuse a (states x actions) float64 table, with a known-row flag per state, that the machine cannot hold."""
    per_state = n_actions * 8 + 1
    check_fits(what, n_states * per_state, per_state, "states")


def _describe(indexer: StateIndexer, state: int) -> str:
    return f"{indexer.observation(int(state))!r} (index {int(state)})"


def _named(indexer: StateIndexer, states: np.ndarray) -> str:
    """'state A, state B, ... (n states)' for an error message."""
    shown = ", ".join(_describe(indexer, s) for s in states[:_SHOWN].tolist())
    more = f", ... ({states.size} states)" if states.size > _SHOWN else f" ({states.size} state(s))"
    return shown + more


def check_probability_rows(
    rows: Any, states: np.ndarray, n_actions: int, indexer: StateIndexer, what: str
) -> np.ndarray:
    """Rows of action probabilities for `states` as float64, normalised; ValueError naming the problem otherwise.

    Each row must hold `n_actions` finite, non-negative numbers summing to 1 (`check_probability_table`).
    """
    array = np.asarray(rows)
    if array.dtype.kind not in "iuf":
        raise ValueError(f"{what} must give action probabilities as numbers, got dtype {array.dtype}")
    array = array.astype(np.float64, copy=False)
    if array.shape != (states.size, n_actions):
        raise ValueError(
            f"{what} must give {n_actions} action probabilities per state, got shape "
            f"{array.shape[1:] if array.ndim == 2 and array.shape[0] == states.size else array.shape}"
        )
    check_probability_table(array, states, what, describe=lambda bad: _named(indexer, bad))
    sums = array.sum(axis=1)
    return array / sums[:, None]


def observations_of(indexer: StateIndexer, states: np.ndarray) -> Any:
    """A batch of observations of state indices, as a VecEnv returns them (an array, or a tuple of arrays)."""
    local = np.unravel_index(np.asarray(states, dtype=np.int64), tuple(indexer.sizes))
    values = [part + int(start) for part, start in zip(local, indexer.starts, strict=True)]
    if indexer.kind == "discrete":
        return values[0]
    if indexer.kind == "tuple":
        return tuple(values)
    return np.stack(values, axis=-1).astype(indexer.space.dtype)


class ActionProbabilities:
    """pi(a|s) of one policy for batches of state indices: a table, "uniform", or rows computed on demand.

    :param n_states: number of states
    :param n_actions: number of actions
    :param what: how error messages name the policy ("behaviour_policy")
    :param indexer: the state indexer (for observations in messages and for computed rows)
    :param table: (n_states, n_actions) probabilities, checked (None for uniform or computed rows)
    :param compute: state indices (unique) -> rows of probabilities, for states not yet known
    :param snapshot: () -> the whole table, taken anew at every `refresh` (a model whose tables change)
    :param action_start: the action space's start (for actions named in messages)
    """

    def __init__(
        self,
        n_states: int,
        n_actions: int,
        what: str,
        indexer: StateIndexer,
        table: np.ndarray | None = None,
        compute: Callable[[np.ndarray], Any] | None = None,
        snapshot: Callable[[], Any] | None = None,
        action_start: int = 0,
    ) -> None:
        self.n_states, self.n_actions, self.what, self.indexer = n_states, n_actions, what, indexer
        self.action_start = action_start
        self.uniform = table is None and compute is None and snapshot is None
        self._compute, self._snapshot = compute, snapshot
        self._table: np.ndarray | None = None
        self._cumulative: np.ndarray | None = None
        self._known: np.ndarray | None = None  # None: every row is known
        if table is not None:
            self._set_table(table)
        elif compute is not None:
            check_table_fits(
                f"the action probabilities of {what} ({n_states:,} states x {n_actions} actions)", n_states, n_actions
            )
            self._table = np.zeros((n_states, n_actions))
            self._known = np.zeros(n_states, dtype=bool)
        elif snapshot is not None:
            self.refresh()

    def _set_table(self, table: Any) -> None:
        self._table = check_probability_rows(table, np.arange(self.n_states), self.n_actions, self.indexer, self.what)
        self._cumulative = None

    @property
    def complete(self) -> bool:
        """Whether every row is known without asking the policy (uniform, a table, a snapshot)."""
        return self._known is None

    def refresh(self) -> None:
        """Forget computed rows and take a new snapshot: the policy may have changed since (a new `learn`)."""
        if self._snapshot is not None:
            self._set_table(self._snapshot())
        elif self._known is not None:
            self._known[:] = False

    def unknown(self, states: np.ndarray) -> np.ndarray:
        """The distinct states among `states` whose rows have not been computed yet."""
        if self._known is None:
            return states[:0]
        states = np.asarray(states).reshape(-1)
        if self._known[states].all():
            return states[:0]
        distinct = np.unique(states)
        return distinct[~self._known[distinct]]

    def rows(self, states: np.ndarray) -> np.ndarray:
        """Probabilities (len(states), n_actions) of the given state indices, computed where not yet known."""
        states = np.asarray(states, dtype=np.int64).reshape(-1)
        if self.uniform:
            return np.full((states.size, self.n_actions), 1.0 / self.n_actions)
        assert self._table is not None  # not uniform: a table, a snapshot or the rows computed so far
        missing = self.unknown(states)
        if missing.size:
            assert self._compute is not None and self._known is not None  # rows go missing only when computed
            computed = check_probability_rows(self._compute(missing), missing, self.n_actions, self.indexer, self.what)
            self._table[missing] = computed
            self._known[missing] = True
        return self._table[states]

    def sample(self, states: np.ndarray, uniforms: np.ndarray) -> np.ndarray:
        """Actions (0-based, int64) for `states`, drawn with the uniform numbers `uniforms` (one per state)."""
        if self.uniform:
            return np.minimum((uniforms * self.n_actions).astype(np.int64), self.n_actions - 1)
        if self._known is None:
            if self._cumulative is None:
                assert self._table is not None  # not uniform and every row known: a table or a snapshot
                self._cumulative = cumulative_by_action(self._table)
            return sample_actions(self._cumulative, states, uniforms)
        return sample_actions(cumulative_by_action(self.rows(states)), np.arange(np.size(states)), uniforms)

    def most_likely(self, states: np.ndarray) -> np.ndarray:
        """The most probable action of each state (0-based; ties: the lowest)."""
        return np.argmax(self.rows(states), axis=1)


class ImportanceRatios:
    """rho(s, a) = pi(a|s) / b(a|s) of a target and a behaviour policy, checked for coverage, per state.

    Coverage: wherever the target takes an action (pi > 0) the behaviour must too (b > 0), or the returns of
    that action would never be seen and the estimates would be biased. Where both policies are tables, every
    state is checked at once here; computed rows are checked when first asked for (`ensure`). A violation is
    a ValueError that names the states and actions.
    """

    def __init__(self, target: ActionProbabilities, behaviour: ActionProbabilities) -> None:
        self.target, self.behaviour = target, behaviour
        n_states, n_actions = target.n_states, target.n_actions
        check_table_fits(f"an importance-ratio table of {n_states:,} states x {n_actions} actions", n_states, n_actions)
        self.table = np.zeros((n_states, n_actions))
        self._known = np.zeros(n_states, dtype=bool)
        self._complete = False
        self.refresh(take_snapshots=False)

    def refresh(self, take_snapshots: bool = True) -> None:
        """Start anew from the policies as they are now (their computed rows forgotten, snapshots retaken)."""
        if take_snapshots:
            self.target.refresh()
            self.behaviour.refresh()
        self._known[:] = False
        self._complete = False
        if self.target.complete and self.behaviour.complete:
            self._fill(np.arange(self.target.n_states))
            self._complete = True

    def _fill(self, states: np.ndarray) -> None:
        target, behaviour = self.target.rows(states), self.behaviour.rows(states)
        uncovered = (target > 0) & (behaviour <= 0)
        if uncovered.any():
            self._refuse(states, target, uncovered)
        self.table[states] = np.divide(target, behaviour, out=np.zeros(target.shape), where=target > 0)
        self._known[states] = True

    def _refuse(self, states: np.ndarray, target: np.ndarray, uncovered: np.ndarray) -> None:
        rows, actions = np.nonzero(uncovered)
        bad_states = states[np.unique(rows)]
        indexer, start = self.target.indexer, self.target.action_start
        examples = ", ".join(
            f"action {int(a) + start} in state {_describe(indexer, states[r])} (target probability {target[r, a]:.3g})"
            for r, a in list(zip(rows.tolist(), actions.tolist(), strict=True))[:_SHOWN]
        )
        raise ValueError(
            f"{self.behaviour.what} gives probability 0 to actions the target policy takes, in {bad_states.size} "
            f"state(s): {examples}{', ...' if rows.size > _SHOWN else ''}. Off-policy Monte Carlo needs coverage: "
            "b(a|s) > 0 wherever pi(a|s) > 0, or the returns of those actions are never seen"
        )

    def ensure(self, states: np.ndarray) -> None:
        """Compute (and check) the ratios of the states not known yet among `states`."""
        if self._complete:
            return
        states = np.asarray(states, dtype=np.int64).reshape(-1)
        if self._known[states].all():
            return
        distinct = np.unique(states)
        self._fill(distinct[~self._known[distinct]])

    def of(self, states: np.ndarray, actions: np.ndarray, valid: np.ndarray | None = None) -> np.ndarray:
        """rho of the taken actions: arrays of any shape (a batch's (time, episode) arrays); 1 where not valid."""
        if not self._complete:
            self.ensure(states if valid is None else states[valid])
        ratios = self.table.reshape(-1)[states * self.table.shape[1] + actions]
        return ratios if valid is None else np.where(valid, ratios, 1.0)


# ------------------------------------------------------------------------------------------ conversion
def check_action_array(actions: Any, n_states: int, n_actions: int, start: int, what: str) -> np.ndarray:
    """An array of one action per state, as the env's action values (`start`..): checked, as int64.

    With an action space that does not start at 0, `greedy_policy` and sb3_mc.dp's policies (0-based indices)
    differ from env actions by `start`; an array valid both ways is read as env actions, with a warning.
    """
    table = np.asarray(actions)
    if table.shape != (n_states,):
        raise ValueError(f"{what} must hold one action per state, shape ({n_states},), got {table.shape}")
    last = start + n_actions - 1
    indices = f" (greedy_policy and sb3_mc.dp's policies are 0-based indices: add the start, {start})" if start else ""
    if table.dtype.kind not in "iu" or table.min() < start or table.max() > last:
        raise ValueError(f"{what} must hold integer actions of the env, {start}..{last}{indices}")
    if start and table.min() >= 0 and table.max() <= n_actions - 1:
        warn(
            f"{what} is read as the env's actions ({start}..{last}); its values are valid 0-based action indices "
            f"too (those of greedy_policy and sb3_mc.dp), which would be off by {start}: if it holds indices, add "
            f"{start}"
        )
    return table.astype(np.int64)


def _action_table(actions: Any, n_states: int, n_actions: int, start: int, what: str) -> np.ndarray:
    """One-hot probabilities of an array of actions (env values), checked against the action space."""
    table = check_action_array(actions, n_states, n_actions, start, f"{what} as actions")
    one_hot = np.zeros((n_states, n_actions))
    one_hot[np.arange(n_states), table.astype(np.int64) - start] = 1.0
    return one_hot


def _tabular_control_snapshot(
    model: Any, n_states: int, n_actions: int, epsilon: float | None
) -> Callable[[], np.ndarray]:
    """Epsilon-soft probabilities over a MonteCarloControl's greedy actions, as they are when called.

    `epsilon` None reads the model's own exploration rate (`policy.epsilon`) at each call; 0 is its greedy policy.
    """
    policy = model.policy

    def snapshot() -> np.ndarray:
        rate = float(policy.epsilon) if epsilon is None else epsilon
        table = np.full((n_states, n_actions), rate / n_actions)
        table[np.arange(n_states), np.asarray(policy.greedy)] += 1.0 - rate
        return table

    return snapshot


def _distribution_rows(model: Any, indexer: StateIndexer) -> Callable[[np.ndarray], np.ndarray]:
    """Rows from an SB3 policy's categorical distribution (PPO, A2C) for a batch of states."""
    import torch as th

    def compute(states: np.ndarray) -> np.ndarray:
        obs, _ = model.policy.obs_to_tensor(observations_of(indexer, states))
        with th.no_grad():
            distribution = model.policy.get_distribution(obs).distribution
        probs = getattr(distribution, "probs", None)
        if probs is None:
            raise ValueError(
                f"{type(model).__name__}'s action distribution is {type(distribution).__name__}, not categorical: "
                "it has no probabilities per action"
            )
        return probs.detach().cpu().numpy().astype(np.float64)

    return compute


def _predict_rows(model: Any, indexer: StateIndexer, n_actions: int, start: int) -> Callable[[np.ndarray], Any]:
    """One-hot rows of a model's deterministic actions (`predict(obs, deterministic=True)`) for a batch."""

    def compute(states: np.ndarray) -> np.ndarray:
        actions, _ = model.predict(observations_of(indexer, states), deterministic=True)
        actions = np.asarray(actions).reshape(-1).astype(np.int64) - start
        if actions.shape != states.shape or actions.min() < 0 or actions.max() >= n_actions:
            raise ValueError(f"{type(model).__name__}.predict() returned actions outside the action space")
        one_hot = np.zeros((states.size, n_actions))
        one_hot[np.arange(states.size), actions] = 1.0
        return one_hot

    return compute


def _callable_rows(function: Callable[[Any], Any], indexer: StateIndexer) -> Callable[[np.ndarray], list]:
    """Rows from a callable of one observation, called once per state."""

    def compute(states: np.ndarray) -> list:
        return [np.asarray(function(indexer.observation(s)), dtype=np.float64).reshape(-1) for s in states.tolist()]

    return compute


def _callable_action_rows(
    function: Callable[[Any], Any], indexer: StateIndexer, n_actions: int, start: int, what: str
) -> Callable[[np.ndarray], np.ndarray]:
    """One-hot rows of a callable target's actions (env values), called once per state: a deterministic policy.

    An answer that is not an action of the space is a ValueError naming the observation, as on-policy.
    """

    def compute(states: np.ndarray) -> np.ndarray:
        one_hot = np.zeros((states.size, n_actions))
        for row, state in enumerate(states.tolist()):
            observation = indexer.observation(state)
            action = function(observation)
            integer = isinstance(action, (int, np.integer)) and not isinstance(action, (bool, np.bool_))
            if not integer or not start <= int(action) < start + n_actions:
                raise ValueError(
                    f"{what} returned {action!r} for the observation {observation!r}: it must return an "
                    f"action (an integer from {start} to {start + n_actions - 1})"
                )
            one_hot[row, int(action) - start] = 1.0
        return one_hot

    return compute


def _check_model_spaces(model: Any, indexer: StateIndexer, n_actions: int, what: str) -> None:
    space, actions = getattr(model, "observation_space", None), getattr(model, "action_space", None)
    if space is not None and space != indexer.space:
        raise ValueError(f"{what} is a model of the observation space {space}, not of this env's {indexer.space}")
    if actions is not None and getattr(actions, "n", None) != n_actions:
        raise ValueError(f"{what} is a model of the action space {actions}, not of {n_actions} actions")


def action_probabilities(
    policy: Any,
    indexer: StateIndexer,
    n_actions: int,
    action_start: int = 0,
    what: str = "behaviour_policy",
    deterministic: bool = False,
    callables: bool = True,
) -> ActionProbabilities:
    """The `ActionProbabilities` of a policy given as "uniform", an array, a callable or an SB3 model.

    `deterministic` reads a model as its deterministic policy (its greedy or most likely action: a target
    evaluated with `deterministic=True`); otherwise as the distribution it acts with. `callables=False` reads a
    callable as a target's, which returns actions: with `deterministic` the one-hot policy of its actions (asked
    once per state until `refresh`), without it refused (its probabilities are unknown).
    """
    n_states = indexer.n_states
    common: dict[str, Any] = {
        "n_states": n_states,
        "n_actions": n_actions,
        "what": what,
        "indexer": indexer,
        "action_start": action_start,
    }
    if isinstance(policy, str):
        if policy != "uniform":
            raise ValueError(f"{what} as a string must be 'uniform', got {policy!r}")
        result = ActionProbabilities(**common)
    elif isinstance(policy, (np.ndarray, list, tuple)):
        array = np.asarray(policy)
        if array.dtype == np.bool_ or array.dtype.kind not in "iuf":
            raise ValueError(f"{what} as an array must hold numbers, got dtype {array.dtype}")
        if array.ndim == 1:
            table = _action_table(array, n_states, n_actions, action_start, what)
        elif array.ndim == 2:
            if array.shape != (n_states, n_actions):
                raise ValueError(
                    f"{what} as probabilities must have shape (n_states, n_actions) = ({n_states}, {n_actions}), "
                    f"got {array.shape}"
                )
            table = array
        else:
            raise ValueError(
                f"{what} as an array must be ({n_states},) actions or ({n_states}, {n_actions}) probabilities, got "
                f"shape {array.shape}"
            )
        result = ActionProbabilities(**common, table=table)
    elif hasattr(policy, "predict") or hasattr(policy, "policy"):
        result = _model_probabilities(policy, common, action_start, deterministic)
    elif callable(policy) and not callables:
        if not deterministic:
            raise ValueError(
                f"off-policy evaluation needs the probabilities of {what}, and a callable target returns actions, "
                "which with deterministic=False are a distribution it does not give: pass deterministic=True (its "
                "actions as a deterministic policy), or give the probabilities as an (n_states, n_actions) array"
            )
        result = ActionProbabilities(
            **common, compute=_callable_action_rows(policy, indexer, n_actions, action_start, what)
        )
    elif callable(policy):
        result = ActionProbabilities(**common, compute=_callable_rows(policy, indexer))
    else:
        raise ValueError(
            f"{what} must be 'uniform', an array of probabilities (n_states, n_actions) or of actions (n_states,), "
            f"a callable from an observation to action probabilities, or an SB3 model; got {type(policy).__name__}"
        )
    return result


def _model_probabilities(model: Any, common: dict, start: int, deterministic: bool) -> ActionProbabilities:
    indexer, n_states, n_actions, what = common["indexer"], common["n_states"], common["n_actions"], common["what"]
    _check_model_spaces(model, indexer, n_actions, what)
    policy = getattr(model, "policy", None)
    if hasattr(policy, "greedy") and hasattr(policy, "epsilon"):  # MonteCarloControl's TabularPolicy
        epsilon = 0.0 if deterministic else None  # its greedy policy, or how it explores now
        return ActionProbabilities(**common, snapshot=_tabular_control_snapshot(model, n_states, n_actions, epsilon))
    if deterministic and hasattr(model, "predict"):
        return ActionProbabilities(**common, compute=_predict_rows(model, indexer, n_actions, start))
    if hasattr(policy, "get_distribution") and hasattr(policy, "obs_to_tensor"):
        return ActionProbabilities(**common, compute=_distribution_rows(model, indexer))
    name = type(model).__name__
    if hasattr(policy, "q_net"):
        raise ValueError(
            f"{what} is a {name}, which acts epsilon-greedily on its Q network with an exploration schedule and "
            "has no action distribution to read: give its probabilities as an (n_states, n_actions) array or a "
            "callable from an observation to probabilities"
        )
    raise ValueError(
        f"{what} is a {name} without action probabilities (no policy.get_distribution): give them as an "
        "(n_states, n_actions) array or a callable from an observation to probabilities"
    )
