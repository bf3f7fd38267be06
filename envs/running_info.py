"""`RUNNING_INFO`: the one read-only info dict that the native VecEnvs give every env that did not finish a step."""

from __future__ import annotations

from typing import Any


class _RunningInfo(dict):
    """The info of an env that did not finish this step: `{"TimeLimit.truncated": False}`, shared, read-only.

    Building thousands of fresh dicts per step would cost more than the whole numpy step, so every env
    that is still running gets this one object. Copies (`dict(info)`, `info.copy()`, `deepcopy`) are
    ordinary dicts; writing into it raises a TypeError instead of leaking into other envs.
    """

    def _read_only(self, *args: Any, **kwargs: Any) -> None:
        raise TypeError(
            "this VecEnv shares one read-only info dict between the envs that did not finish this step; "
            "copy it first (dict(info)) to modify it"
        )

    __setitem__ = __delitem__ = __ior__ = update = setdefault = pop = popitem = clear = _read_only  # type: ignore[assignment]

    def __copy__(self) -> dict:
        return dict(self)

    def __deepcopy__(self, memo: dict) -> dict:
        return dict(self)

    def __reduce__(self) -> tuple:
        return (dict, (dict(self),))


RUNNING_INFO = _RunningInfo({"TimeLimit.truncated": False})
