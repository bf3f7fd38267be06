"""Reading an attribute of a VecEnv's first env without killing a SubprocVecEnv worker."""

from __future__ import annotations

from typing import Any


def first_env_attr(env: Any, name: str, default: Any = None) -> Any:
    """`name` of the first env of a VecEnv (Gymnasium wrappers see through to the base env), else `default`.

    A SubprocVecEnv worker asked by `get_attr` for an attribute its env lacks raises inside the worker and
    dies, so the VecEnv is asked with `has_attr` first (SB3's VecEnvs all have it; a VecEnv without it is asked
    directly, in a try).
    """
    has_attr = getattr(env, "has_attr", None)
    if callable(has_attr):
        try:
            if not has_attr(name):
                return default
        except Exception:  # a VecEnv that cannot tell: ask get_attr below
            pass
    try:
        value = env.get_attr(name, indices=[0])[0]
    except Exception:  # no such attribute, no get_attr, or an env that refuses to answer
        return default
    return value
