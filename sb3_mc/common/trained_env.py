"""Which env a model was trained on, saved with it, so that loading it into another env is noticed.

Two envs with the same spaces (the 4x3 world and a 3x4 world are both `Discrete(12)`) accept each other's
tables, but the states mean different cells. The identity is the grid's layout where there is one, else the
env's registered id with its keyword arguments; an env with neither has no identity and is not checked.
"""

from __future__ import annotations

import json
from typing import Any

from stable_baselines3.common.vec_env import VecEnv

from sb3_mc.common.user_warnings import warn
from sb3_mc.common.vec_attrs import first_env_attr

__all__ = ["env_identity", "describe_identity", "warn_if_other_env"]

#: Keyword arguments that change how an env looks or starts, not which MDP it is.
_NOT_IDENTITY = frozenset({"render_mode", "exploring_starts", "max_episode_steps", "disable_env_checker"})


def env_identity(env: Any) -> dict[str, Any] | None:
    """{"layout": ...} for a grid world, {"id": ..., "kwargs": ...} for a registered env, else None."""
    if env is None:
        return None
    layout = _first_attr(env, "layout")
    if layout is not None and hasattr(layout, "kwargs"):
        return {"layout": _plain(layout.kwargs())}
    if _first_attr(env, "sab") is not None and _first_attr(env, "natural") is not None:  # envs.BlackjackVecEnv
        return {
            "id": "Blackjack-v1",
            "kwargs": {"natural": bool(_first_attr(env, "natural")), "sab": bool(_first_attr(env, "sab"))},
        }
    spec = _first_attr(env, "spec")
    if spec is None or not getattr(spec, "id", None):
        return None
    kwargs = {key: value for key, value in (spec.kwargs or {}).items() if key not in _NOT_IDENTITY}
    return {"id": spec.id, "kwargs": _plain(kwargs)}


def describe_identity(identity: dict[str, Any]) -> str:
    """A short text for a message: the grid's size and terminals, or the id with its kwargs."""
    if "layout" in identity:
        layout = identity["layout"]
        return (
            f"a grid world of {layout['rows']} rows x {layout['cols']} columns (obstacles {layout['obstacles']}, "
            f"terminals {layout['terminals']}, start {layout['start']})"
        )
    kwargs = identity.get("kwargs") or {}
    shown = ", ".join(f"{key}={value!r}" for key, value in sorted(kwargs.items()))
    return f"{identity['id']}({shown})" if shown else identity["id"]


def warn_if_other_env(saved: dict[str, Any] | None, env: Any, path: Any, into: str = "is loaded into") -> None:
    """Warn (once per load or set_env) when `env` is known to be another env than the one the model was saved
    with (or, for `set_env`, last had)."""
    if saved is None or env is None:
        return
    current = env_identity(env)
    if current is None or _canonical(current) == _canonical(saved):
        return
    warn(
        f"{path} was trained on {describe_identity(saved)} but {into} {describe_identity(current)}: both have "
        "the same spaces, so the table fits, but this env's states or rules differ, so its values and policy are "
        "not this env's. Use the env it was trained on (or retrain).",
    )


def _first_attr(env: Any, name: str) -> Any:
    """`name` of the (first) env: through VecEnv wrappers and Gymnasium wrappers, None where it is missing."""
    if isinstance(env, VecEnv):
        inner = env.unwrapped
        if hasattr(inner, name):
            return getattr(inner, name)
        return first_env_attr(inner, name)
    unwrapped = getattr(env, "unwrapped", env)
    if name == "spec":
        return getattr(env, "spec", None)
    return getattr(unwrapped, name, None)


def _plain(value: Any) -> Any:
    """JSON-friendly and comparable: tuples as lists, numpy scalars as Python numbers."""
    return json.loads(json.dumps(value, default=_default))


def _default(value: Any) -> Any:
    if hasattr(value, "tolist"):
        return value.tolist()
    if isinstance(value, (set, frozenset)):
        return sorted(value)
    return repr(value)


def _canonical(identity: dict[str, Any]) -> str:
    return json.dumps(identity, sort_keys=True)
