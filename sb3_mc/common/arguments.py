"""Checks of the arguments SB3's `BaseAlgorithm` takes, before it sees them (it would raise TypeErrors, or accept
nonsense): the policy, the env, policy_kwargs, logging, seed and device."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import torch as th
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.vec_env import VecEnv

from sb3_mc.common.hyperparameters import (
    HyperparameterError,
    check_integer,
    check_path_or_none,
    check_seed,
    check_verbose,
)
from sb3_mc.common.tabular_spaces import check_tabular_spaces

__all__ = ["check_construction_arguments", "check_device", "check_env_spaces"]


def check_construction_arguments(
    algorithm: type[Any],  # a TabularMonteCarlo subclass (not imported: it imports this module)
    policy: Any,
    env: Any,
    policy_kwargs: Any,
    stats_window_size: Any,
    tensorboard_log: Any,
    verbose: Any,
    seed: Any,
    device: Any,
) -> None:
    """Check what SB3's BaseAlgorithm takes before it sees it (it would raise TypeErrors, or accept nonsense)."""
    aliases = getattr(algorithm, "policy_aliases", {})
    if isinstance(policy, str):
        if aliases and policy not in aliases:
            raise HyperparameterError(f"policy {policy!r} is unknown; {algorithm.__name__} takes {sorted(aliases)}")
    elif not (isinstance(policy, type) and issubclass(policy, BasePolicy)):
        names = ", ".join(repr(name) for name in aliases) or "a policy class"
        raise HyperparameterError(f"policy must be {names} or its class, got {policy!r}")
    if not (env is None or isinstance(env, (str, gym.Env, VecEnv))):
        raise HyperparameterError(
            f"env must be a Gymnasium env, an env id or an SB3 VecEnv, got {type(env).__name__} {env!r}"
        )
    if policy_kwargs is not None and not isinstance(policy_kwargs, dict):
        raise HyperparameterError(f"policy_kwargs must be None or a dict, got {policy_kwargs!r}")
    if policy_kwargs and "epsilon" in policy_kwargs and algorithm._offers_epsilon():
        name = algorithm.__name__
        raise HyperparameterError(
            f"policy_kwargs epsilon would be overridden by {name}'s own epsilon, which both learning and "
            f"predict(deterministic=False) use: pass {name}(..., epsilon={policy_kwargs['epsilon']!r}) instead"
        )
    check_integer("stats_window_size", stats_window_size, low=1)
    check_path_or_none("tensorboard_log", tensorboard_log)
    check_verbose(verbose)
    check_seed(seed)
    check_device(device)


def check_device(device: Any) -> None:
    """A device torch knows ("auto" too); the tables live on the CPU whatever it is (a warning says so)."""
    if isinstance(device, str) and device == "auto":
        return
    try:
        th.device(device)
    except (RuntimeError, TypeError, ValueError):
        raise HyperparameterError(f"device must be 'cpu', 'auto' or another torch device, got {device!r}") from None


def check_env_spaces(env: Any) -> None:
    """The spaces of an env (not of an id or None, which are checked once made) are tabular; ValueError otherwise."""
    if env is None or isinstance(env, str):
        return
    check_tabular_spaces(env.observation_space, env.action_space)
