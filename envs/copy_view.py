"""`CopyView`: one copy of a native VecEnv seen as a scalar Gymnasium env, for `get_attr`, `set_attr`, `env_method`."""

from __future__ import annotations

from typing import Any, ClassVar, Protocol

import numpy as np


class CopyOwner(Protocol):
    """What a view needs of the VecEnv whose copy it stands for (`NativeVecEnv` provides it).

    Declared here so that this module needs nothing of the VecEnvs: they import it, not the other way round.
    """

    shared_names: frozenset[str]

    def shared_value(self, name: str) -> Any:
        """The value of the shared attribute `name`, the same for every copy."""

    def fixed_message(self, name: str, is_method: bool = False) -> str:
        """The error message of setting `name` on a copy, which cannot be done."""

    def missing_message(self, name: str, index: int) -> str:
        """The error message of reading `name` from copy `index`, which has no such attribute."""


class CopyView:
    """Mixin, listed before a `gym.Env` class, for an object that stands for copy `index` of a `NativeVecEnv`.

    A native VecEnv keeps the states of its copies in numpy arrays, so it has no env object per copy; its
    `get_attr`, `set_attr` and `env_method` act on these views instead, as DummyVecEnv's act on its envs:

    - the per-copy state (the properties named in `per_copy`, e.g. the grid world's `s`) reads and writes the
      VecEnv's arrays, checked by the VecEnv;
    - what all copies share (`vec.shared_names`: the world, the rules, the spaces, the generator) is read from
      the VecEnv, and setting it, or anything else the env class defines, is refused with a message that says
      what to do instead;
    - any other attribute set on a view stays on that view, for this copy only (the VecEnv keeps its views);
    - methods are the env class's, bound to the view (`render` draws this copy), Gymnasium's `get_wrapper_attr`
      and `set_wrapper_attr` included; `reset` and `step` are refused: the VecEnv steps all its copies at once.

    The env class's own `__init__` is not called: the world is the VecEnv's.
    """

    per_copy: ClassVar[tuple[str, ...]] = ()
    _vec: Any = None  # class defaults, so that they count as the class's and cannot be set
    _index: int = -1

    def __init__(self, vec: CopyOwner, index: int) -> None:
        object.__setattr__(self, "_vec", vec)
        object.__setattr__(self, "_index", index)

    def __getattr__(self, name: str) -> Any:
        vec = self._vec
        if vec is None or name.startswith("__"):
            raise AttributeError(name)
        if name in vec.shared_names:
            return vec.shared_value(name)
        raise AttributeError(vec.missing_message(name, self._index))

    def __setattr__(self, name: str, value: Any) -> None:
        if name not in self.per_copy and (name in self._vec.shared_names or hasattr(type(self), name)):
            raise AttributeError(self._vec.fixed_message(name, is_method=callable(getattr(type(self), name, None))))
        object.__setattr__(self, name, value)

    @property
    def render_mode(self) -> str | None:
        return self._vec.shared_value("render_mode")

    @property
    def spec(self) -> Any:
        return self._vec.shared_value("spec")

    @property
    def np_random(self) -> np.random.Generator:
        """The VecEnv's one generator, which all its copies draw from."""
        return self._vec.shared_value("np_random")

    @property
    def np_random_seed(self) -> int:
        return self._vec.shared_value("np_random_seed")

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> Any:
        raise AttributeError(self._whole_vec_only("reset"))

    def step(self, action: Any) -> Any:
        raise AttributeError(self._whole_vec_only("step"))

    def _whole_vec_only(self, method: str) -> str:
        kind = type(self._vec).__name__
        return (
            f"call {method}() on the {kind} itself, not through env_method: it steps all its copies at once "
            f"(copy {self._index} has no env of its own)"
        )

    def __repr__(self) -> str:
        return f"<copy {self._index} of {type(self._vec).__name__}>"

    __str__ = __repr__
