"""Where hyperparameters are checked: one function per kind, each raising a ValueError that names the argument.

The algorithms check their hyperparameters at construction, when a model is loaded (SB3's `load` may change
them through `custom_objects` or keyword arguments) and at the start of every `learn` (a user or RL Zoo may
have set them as attributes in between), so a bad value is refused before any state changes, and a good new
value takes effect.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from sb3_mc.common.time_limits import AUTO_STEPS_PER_STATE

__all__ = [
    "HyperparameterError",
    "check_averaging",
    "check_common_hyperparameters",
    "check_epsilon",
    "check_flag",
    "check_max_episode_steps",
    "check_non_negative",
    "check_unit_interval",
]


class HyperparameterError(ValueError):
    """A hyperparameter has a value that is not allowed (the message names it and says what is)."""


def check_unit_interval(name: str, value: float, low_open: bool, allow_zero: bool = False) -> float:
    """Validate a hyperparameter in (0, 1] (low_open) or [0, 1]; raise ValueError naming it."""
    if isinstance(value, (str, bytes, bool, np.bool_)):
        raise HyperparameterError(f"{name} must be a number, got {value!r}")
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise HyperparameterError(f"{name} must be a number, got {value!r}") from None
    ok = (0.0 < value <= 1.0) if low_open and not allow_zero else (0.0 <= value <= 1.0)
    if not ok:
        interval = "(0, 1]" if low_open and not allow_zero else "[0, 1]"
        raise HyperparameterError(f"{name} must be in {interval}, got {value!r}")
    return value


def _positive_or_none(name: str, value: Any) -> None:
    if value is not None and (isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1):
        raise HyperparameterError(f"{name} must be a positive integer or None, got {value!r}")


def check_common_hyperparameters(
    gamma: float, first_visit: Any, max_episode_steps: Any, episodes_per_update: Any
) -> None:
    """Validate the hyperparameters every tabular Monte Carlo algorithm takes; ValueError names the bad one."""
    check_unit_interval("gamma", gamma, low_open=True)
    if not isinstance(first_visit, (bool, np.bool_)):
        raise HyperparameterError(
            f"first_visit must be True (first-visit MC) or False (every-visit), got {first_visit!r}"
        )
    check_max_episode_steps(max_episode_steps)
    _positive_or_none("episodes_per_update", episodes_per_update)


def check_averaging(alpha: Any, recency: Any) -> tuple[float | None, int]:
    """Validate alpha (None or in (0, 1]) and recency (integer 0..20); return them normalised."""
    alpha = None if alpha is None else check_unit_interval("alpha", alpha, low_open=True)
    if isinstance(recency, bool) or not isinstance(recency, (int, np.integer)) or not 0 <= recency <= 20:
        raise HyperparameterError(f"recency must be an integer from 0 (plain sample averages) to 20, got {recency!r}")
    return alpha, int(recency)


def check_flag(name: str, value: Any) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise HyperparameterError(f"{name} must be True or False, got {value!r}")
    return bool(value)


def check_non_negative(name: str, value: Any) -> float:
    if isinstance(value, (str, bytes, bool, np.bool_)):
        raise HyperparameterError(f"{name} must be a finite number >= 0, got {value!r}")
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise HyperparameterError(f"{name} must be a finite number >= 0, got {value!r}") from None
    if not (number >= 0.0 and np.isfinite(number)):
        raise HyperparameterError(f"{name} must be a finite number >= 0, got {value!r}")
    return number


def check_epsilon(epsilon: Any) -> float | Callable[[float], float]:
    """epsilon: a number in [0, 1], or an SB3 schedule (a callable of progress_remaining) that stays in [0, 1]."""
    if callable(epsilon):
        for progress in (1.0, 0.5, 0.0):
            check_unit_interval(f"epsilon schedule at progress_remaining={progress}", epsilon(progress), low_open=False)
        return epsilon
    return check_unit_interval("epsilon", epsilon, low_open=False)


def check_max_episode_steps(value: Any) -> int | str | None:
    """A positive integer, None (never cut) or "auto"; ValueError otherwise."""
    if value is None or (isinstance(value, str) and value == "auto"):
        return value
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise HyperparameterError(
            f"max_episode_steps must be a positive integer, None (never cut an episode) or 'auto' (cut only envs "
            f"without a time limit of their own, after {AUTO_STEPS_PER_STATE} steps per state), got {value!r}"
        )
    return int(value)
