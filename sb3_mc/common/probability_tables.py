"""Tables of action probabilities, (states, actions): the one check of their rows, and sampling from them.

Both off-policy algorithms keep behaviour (and target) policies as such tables: `MonteCarloPrediction` through
`sb3_mc.common.policy_probabilities`, `OffPolicyMonteCarloControl` through its `behaviour` argument
(`check_behaviour`). Actions are drawn by inverse transform from cumulative sums by action, one uniform number
per state, so that the same numbers give the same actions whichever algorithm draws them.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from sb3_mc.common.hyperparameters import HyperparameterError

__all__ = [
    "BEHAVIOURS",
    "PROBABILITY_TOLERANCE",
    "check_behaviour",
    "check_probability_table",
    "cumulative_by_action",
    "epsilon_greedy",
    "sample_actions",
    "state_indices_text",
]

#: How far a row of probabilities may sum from 1: float32 softmax outputs of SB3 models stay well within it,
#: and a table typed in by hand (thirds, tenths) is off by a few ulps only.
PROBABILITY_TOLERANCE = 1e-6

#: The behaviours `OffPolicyMonteCarloControl` knows by name (besides a table of probabilities).
BEHAVIOURS = ("epsilon_greedy", "uniform")


def state_indices_text(states: np.ndarray, limit: int = 5) -> str:
    """'states 2, 7' (at most `limit` of them, then 'and n more') for an error message."""
    shown = ", ".join(str(int(s)) for s in states[:limit])
    more = f" and {states.size - limit} more" if states.size > limit else ""
    return f"state{'s' if states.size > 1 else ''} {shown}{more}"


def check_probability_table(
    table: np.ndarray,
    states: np.ndarray,
    what: str,
    describe: Callable[[np.ndarray], str] = state_indices_text,
    positive: bool = False,
    error: type[ValueError] = ValueError,
) -> np.ndarray:
    """Refuse rows that are not probabilities; `table` (float64, one row per entry of `states`) as it is otherwise.

    A row must be finite, non-negative (every entry > 0 with `positive`: a soft policy) and sum to 1 within
    `PROBABILITY_TOLERANCE`. The error (of class `error`) names `what` and the offending states, as `describe`
    (of an array of state indices) puts them.
    """
    bad = ~np.isfinite(table).all(axis=1)
    if bad.any():
        raise error(f"{what} has NaN or infinite values: non-finite probabilities in {describe(states[bad])}")
    if positive:
        bad = (table <= 0.0).any(axis=1)
        if bad.any():
            first = table[np.flatnonzero(bad)[0]].min()
            raise error(
                f"{what} must be soft (every probability > 0: the greedy target may come to take any action), but "
                f"{describe(states[bad])} give an action probability {first:g}"
            )
    else:
        bad = (table < 0.0).any(axis=1)
        if bad.any():
            raise error(f"{what} gives negative probabilities in {describe(states[bad])}")
    sums = table.sum(axis=1)
    bad = np.abs(sums - 1.0) > PROBABILITY_TOLERANCE
    if bad.any():
        first = float(sums[np.flatnonzero(bad)[0]])
        raise error(
            f"{what}'s rows must sum to 1, but its probabilities do not sum to 1 in {describe(states[bad])} "
            f"(the first sums to {first!r})"
        )
    return table


def cumulative_by_action(rows: np.ndarray) -> np.ndarray:
    """Cumulative probabilities by action, (n_actions, len(rows)), for `sample_actions`.

    Column j of a row is P(action <= j), set to exactly 1 from the row's last action of positive probability
    on, so that rounding never lets a uniform number fall past it.
    """
    cumulative = np.cumsum(rows, axis=1)
    last = rows.shape[1] - 1 - np.argmax(rows[:, ::-1] > 0, axis=1)
    cumulative[np.arange(rows.shape[1])[None, :] >= last[:, None]] = 1.0
    return np.ascontiguousarray(cumulative.T)


# Up to this many actions, sampling compares one contiguous column of cumulative probabilities at a time.
_COLUMNWISE_ACTIONS = 32


def sample_actions(cumulative: np.ndarray, states: np.ndarray, uniforms: np.ndarray) -> np.ndarray:
    """Actions (0-based, int64) of `states` drawn with uniform numbers in [0, 1), from `cumulative_by_action`.

    Action a is drawn when cumulative[a - 1] <= u < cumulative[a], so an action of probability 0 never is. With
    few actions, one gather and comparison per action (contiguous rows of the transposed table) is several
    times faster than comparing gathered (states, actions) rows.
    """
    n_actions = cumulative.shape[0]
    if n_actions > _COLUMNWISE_ACTIONS:
        return np.count_nonzero(cumulative[:, states].T <= uniforms[:, None], axis=1)
    actions = np.zeros(np.shape(states), dtype=np.int64)
    for column in cumulative[:-1]:
        actions += column[states] <= uniforms
    return actions


def epsilon_greedy(
    greedy: np.ndarray, random_actions: np.ndarray, uniform: np.ndarray, epsilon: float, n_actions: int
) -> tuple[np.ndarray, np.ndarray]:
    """The greedy actions, each replaced by a uniformly random one with probability epsilon; and the probability
    epsilon-greedy gives the action taken: 1 - epsilon + epsilon / n for the greedy one, epsilon / n otherwise."""
    actions = np.where(uniform < epsilon, random_actions, greedy)
    low = epsilon / n_actions
    return actions, np.where(actions == greedy, 1.0 - epsilon + low, low)


def check_behaviour(behaviour: Any, n_states: int | None = None, n_actions: int | None = None) -> str | np.ndarray:
    """`OffPolicyMonteCarloControl`'s behaviour: a name of `BEHAVIOURS`, or a soft probability table (float64, a
    copy); HyperparameterError naming what is wrong. The table's shape is checked once the numbers of states and
    actions are known.

    The target policy is greedy with respect to a Q that keeps changing, so any action may become the greedy one:
    the behaviour must be soft, every probability > 0.
    """
    if isinstance(behaviour, str):
        if behaviour not in BEHAVIOURS:
            raise HyperparameterError(
                f"behaviour must be 'epsilon_greedy', 'uniform' or an (n_states, n_actions) array of probabilities, "
                f"got {behaviour!r}"
            )
        return behaviour
    try:
        table = np.array(behaviour, dtype=np.float64)
    except (TypeError, ValueError):
        raise HyperparameterError(
            f"behaviour must be 'epsilon_greedy', 'uniform' or an (n_states, n_actions) array of probabilities, "
            f"got {type(behaviour).__name__} {behaviour!r}"
        ) from None
    if table.ndim != 2 or 0 in table.shape:
        raise HyperparameterError(f"behaviour must be an (n_states, n_actions) array, got shape {table.shape}")
    if n_states is not None and table.shape != (n_states, n_actions):
        raise HyperparameterError(
            f"behaviour must have shape (n_states, n_actions) = ({n_states}, {n_actions}) for this env, got "
            f"{table.shape}"
        )
    states = np.arange(table.shape[0])
    return check_probability_table(table, states, "behaviour", positive=True, error=HyperparameterError)
