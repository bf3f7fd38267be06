"""Where hyperparameters are checked: one function per kind, each raising a ValueError that names the argument.

The algorithms check their hyperparameters at construction, when a model is loaded (SB3's `load` may change
them through `custom_objects` or keyword arguments) and at the start of every `learn` (a user or RL Zoo may
have set them as attributes in between), so a bad value is refused before any state changes, and a good new
value takes effect. Strings and bools are refused where numbers belong (`gamma="0.9"` is a mistake, not a
number), and integral floats are accepted where SB3 accepts them (`learn(1e4)`).
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from typing import Any, Literal, overload

import numpy as np

from sb3_mc.common.time_limits import AUTO_STEPS_PER_STATE

__all__ = [
    "GAMMA_MIN",
    "HyperparameterError",
    "check_alpha",
    "check_epsilon",
    "check_finite",
    "check_integer",
    "check_max_episode_steps",
    "check_non_negative",
    "check_path_or_none",
    "check_recency",
    "check_recency_horizon",
    "check_seed",
    "check_unit_interval",
    "check_verbose",
]

# A smaller discount makes every return its first reward and gamma**t underflow within a few steps.
GAMMA_MIN = 1e-6


class HyperparameterError(ValueError):
    """A hyperparameter has a value that is not allowed (the message names it and says what is)."""


def _is_text_or_flag(value: Any) -> bool:
    return isinstance(value, (str, bytes, bool, np.bool_))


def _number(name: str, value: Any, allowed: str) -> float:
    """`value` as a float; strings, bools and non-numbers are refused with `allowed` in the message."""
    if _is_text_or_flag(value):
        raise HyperparameterError(f"{name} must be {allowed}, got {value!r}")
    try:
        return float(value)
    except (TypeError, ValueError, OverflowError):
        raise HyperparameterError(f"{name} must be {allowed}, got {value!r}") from None


def check_unit_interval(name: str, value: Any, low_open: bool, low: float = 0.0) -> float:
    """A number in (low, 1] (low_open) or [low, 1]; ValueError naming it otherwise."""
    interval = f"({low:g}, 1]" if low_open else f"[{low:g}, 1]"
    number = _number(name, value, f"a number in {interval}")
    ok = (low < number <= 1.0) if low_open else (low <= number <= 1.0)
    if not ok:
        raise HyperparameterError(f"{name} must be a number in {interval}, got {value!r}")
    return number


def check_finite(name: str, value: Any) -> float:
    """A finite number (no NaN, no infinity)."""
    number = _number(name, value, "a finite number")
    if not math.isfinite(number):
        raise HyperparameterError(f"{name} must be a finite number, got {value!r}")
    return number


def check_non_negative(name: str, value: Any) -> float:
    """A finite number >= 0."""
    number = _number(name, value, "a finite number >= 0")
    if not (number >= 0.0 and math.isfinite(number)):
        raise HyperparameterError(f"{name} must be a finite number >= 0, got {value!r}")
    return number


@overload
def check_integer(
    name: str, value: Any, low: int = 1, high: int | None = None, none_ok: Literal[False] = False
) -> int: ...


@overload
def check_integer(
    name: str, value: Any, low: int = 1, high: int | None = None, none_ok: bool = False
) -> int | None: ...


def check_integer(name: str, value: Any, low: int = 1, high: int | None = None, none_ok: bool = False) -> int | None:
    """An integer in [low, high] (None too if `none_ok`); an integral float such as 1e4 counts, 1.5 does not."""
    allowed = f"an integer >= {low}" if high is None else f"an integer from {low} to {high}"
    if none_ok:
        allowed += " or None"
    if value is None and none_ok:
        return None
    if _is_text_or_flag(value) or value is None:
        raise HyperparameterError(f"{name} must be {allowed}, got {value!r}")
    if isinstance(value, (int, np.integer)):
        number = int(value)
    else:
        real = _number(name, value, allowed)
        if not (math.isfinite(real) and real == int(real)):
            raise HyperparameterError(f"{name} must be {allowed}, got {value!r}")
        number = int(real)
    if number < low or (high is not None and number > high):
        raise HyperparameterError(f"{name} must be {allowed}, got {value!r}")
    return number


def check_seed(value: Any) -> int | None:
    """None or a non-negative integer below 2**32 (what NumPy's generators take)."""
    return check_integer("seed", value, low=0, high=2**32 - 1, none_ok=True)


def check_verbose(value: Any) -> int:
    """0 (silent), 1 (info) or 2 (debug), as SB3 has them."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or value not in (0, 1, 2):
        raise HyperparameterError(f"verbose must be 0 (silent), 1 (info) or 2 (debug), got {value!r}")
    return int(value)


def check_path_or_none(name: str, value: Any) -> str | None:
    """None or a path (a string or an os.PathLike)."""
    if value is None:
        return None
    if isinstance(value, (str, os.PathLike)):
        return os.fspath(value)
    raise HyperparameterError(f"{name} must be None or a folder path (str or os.PathLike), got {value!r}")


def check_alpha(alpha: Any) -> float | None:
    """None (weighted sample averages) or a constant step size in (0, 1]."""
    return None if alpha is None else check_unit_interval("alpha", alpha, low_open=True)


def check_recency(recency: Any) -> int | str:
    """An integer 0..20 or "auto" (see `sb3_mc.common.averaging`)."""
    if isinstance(recency, str) and recency == "auto":
        return recency
    if isinstance(recency, (bool, np.bool_)) or not isinstance(recency, (int, np.integer)) or not 0 <= recency <= 20:
        raise HyperparameterError(
            "recency must be an integer from 0 (plain sample averages) to 20 or 'auto' (from the number of "
            f"state-action pairs), got {recency!r}"
        )
    return int(recency)


def check_recency_horizon(value: Any) -> float | str | None:
    """None (the recency clock never levels off), "auto", or a number of episodes > 0."""
    if value is None or (isinstance(value, str) and value == "auto"):
        return value
    allowed = "None (never level off), 'auto' or a number of episodes > 0"
    number = _number("recency_horizon", value, allowed)
    if not (number > 0.0 and math.isfinite(number)):
        raise HyperparameterError(f"recency_horizon must be {allowed}, got {value!r}")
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
