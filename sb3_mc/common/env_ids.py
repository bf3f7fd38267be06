"""Env ids: `Id`, or `module:Id` (Gymnasium imports the module first, so that its envs register).

Gymnasium 1.x registers an env only when the package that defines it is imported. A process that never
imported that package (a SubprocVecEnv worker, an RL Zoo or Ray worker, a notebook) does not know a bare id;
`module:Id` makes `gym.make` import the module itself, wherever it runs. sb3-mc's own grid worlds are known
here by their bare ids too, and `qualified_id` gives the `envs:` form that works in any process.
"""

from __future__ import annotations

import importlib
from collections.abc import Iterable

import gymnasium as gym

OWN_MODULE = "envs"


def split_id(env_id: str) -> tuple[str | None, str]:
    """(module or None, the registered id) of `module:Id` or `Id`."""
    if ":" in env_id:
        module, name = env_id.split(":", 1)
        return module, name
    return None, env_id


def import_gym_packages(packages: Iterable[str] | None) -> None:
    """Import modules so that the envs they define register (RL Zoo's `--gym-packages`); ImportError names one."""
    for package in packages or ():
        try:
            importlib.import_module(package)
        except ImportError as error:
            raise ImportError(f"cannot import gym package {package!r}: {error}") from error


def env_spec(env_id: str) -> gym.envs.registration.EnvSpec:
    """The registered spec of an id (`module:Id` imports the module first); gymnasium's error if unknown."""
    module, name = split_id(env_id)
    importlib.import_module(module or OWN_MODULE)
    return gym.spec(name)


def is_own_env(env_id: str) -> bool:
    """Whether the id is one of sb3-mc's grid worlds (registered by the `envs` package)."""
    entry = env_spec(env_id).entry_point
    return isinstance(entry, str) and entry.startswith(f"{OWN_MODULE}.")


def qualified_id(env_id: str) -> str:
    """`envs:Id` for sb3-mc's own envs given by their bare id (so that any process can make them), else as given."""
    module, name = split_id(env_id)
    if module is None and is_own_env(name):
        return f"{OWN_MODULE}:{name}"
    return env_id
