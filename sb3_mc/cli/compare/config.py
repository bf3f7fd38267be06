"""The settings of `sb3-mc compare`: its defaults, a --config YAML file read and checked, and the two merged.

A --config file updates `DEFAULT_CONFIG` key by key: `gamma` at the top level, one section per algorithm (a
known name such as `a2c`, or `module:Class`) with `n_envs`, `reward_scale` and constructor arguments ("lin_<x>"
strings are linear schedules).
"""

from __future__ import annotations

import copy
import math
import re
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from sb3_mc.cli.compare.algorithms import (
    ALGOS,
    CUSTOM_DEFAULTS,
    DEFAULT_ALGOS,
    KNOWN,
    TABULAR_ALGOS,
    algorithm,
    is_custom,
)
from sb3_mc.cli.shared import CliError, error_text

__all__ = [
    "ALGOS",
    "FORBIDDEN_KEYS",
    "RUN_KEYS",
    "DEFAULT_ALGOS",
    "DEFAULT_CONFIG",
    "TABULAR_ALGOS",
    "check_config",
    "linear_schedule",
    "load_config",
    "merge_config",
    "used_config",
]

# Keys of an algorithm's section that are not constructor arguments.
RUN_KEYS = ("n_envs", "reward_scale")

# The defaults of `sb3-mc compare`, updated key by key by a --config YAML file of the same shape. Per algorithm
# (`sb3_mc.cli.compare.algorithms` holds each one's defaults and where they come from): `n_envs` (envs per run),
# `reward_scale` (deep algorithms: training rewards times this; evaluation is unscaled) and the constructor
# arguments ("lin_<x>" strings are linear schedules). `gamma` is shared by all algorithms and by the
# dynamic-programming optimum.
DEFAULT_CONFIG: dict[str, Any] = {
    # One discount for every algorithm and for the dynamic-programming optimum. 0.999 as in the repo's
    # benches: at gamma = 0.99 the optimal policy of the 4x3 world changes at (2, 2).
    "gamma": 0.999,
    **{name: copy.deepcopy(algo.defaults) for name, algo in KNOWN.items()},
}

_LINEAR = re.compile(r"^lin_([-+0-9.eE]+)$")
_ACTIVATIONS = {"tanh": "Tanh", "relu": "ReLU", "elu": "ELU", "leaky_relu": "LeakyReLU", "gelu": "GELU"}


def linear_schedule(initial: float) -> Callable[[float], float]:
    """An SB3 schedule falling linearly from `initial` (start of training) to 0 (end); "lin_<x>" in a config."""

    def schedule(progress_remaining: float) -> float:
        return progress_remaining * initial

    return schedule


def _resolve(value: Any) -> Any:
    """Config values to constructor values: "lin_<x>" strings become linear schedules."""
    if isinstance(value, str):
        match = _LINEAR.match(value)
        if match:
            return linear_schedule(float(match.group(1)))
    return value


def _policy_kwargs(kwargs: Any) -> Any:
    """`activation_fn` may be given by name ("tanh", "relu", ...) in a config."""
    if not isinstance(kwargs, dict) or not isinstance(kwargs.get("activation_fn"), str):
        return kwargs
    import torch.nn as nn

    name: str = kwargs["activation_fn"]
    cls_name = _ACTIVATIONS.get(name.lower(), name)
    if not hasattr(nn, cls_name):
        choices = ", ".join(_ACTIVATIONS)
        raise ValueError(f"policy_kwargs.activation_fn {name!r} is not a torch.nn activation; use one of {choices}")
    return {**kwargs, "activation_fn": getattr(nn, cls_name)}


def merge_config(user: dict[str, Any] | None, algos: Iterable[str] = ()) -> dict[str, Any]:
    """The defaults updated with a user config: `gamma` replaced, each algorithm's section merged key by key.

    A key set to None (YAML `null`) in an algorithm's section removes it, so the SB3 default applies. A
    `module:Class` algorithm among `algos` gets a section of its own (`n_envs` 1) if the user config has none.

    :param user: the --config file's mapping (None: no file)
    :param algos: the algorithms of the comparison
    """
    config = copy.deepcopy(DEFAULT_CONFIG)
    for name in algos:
        if is_custom(name):
            config.setdefault(name, copy.deepcopy(CUSTOM_DEFAULTS))
    for key, value in (user or {}).items():
        if key in ALGOS or is_custom(str(key)):
            section = config.setdefault(key, {})
            for name, setting in (value or {}).items():
                if setting is None:
                    section.pop(name, None)
                else:
                    section[name] = setting
        else:
            config[key] = value
    return config


FORBIDDEN_KEYS = {
    "gamma": "gamma is shared by all algorithms: set it at the top level of the config",
    "seed": "seeds come from --seeds",
    "env": "the env comes from --env",
    "policy": "the policy is fixed (TabularPolicy for mc, LinearPolicy for ars, MlpLstmPolicy for recurrentppo, "
    "MlpPolicy for the other deep algorithms)",
    "device": "runs are on the CPU",
    "verbose": "runs are silent",
}


# -------------------------------------------------------------------------------------------- config
def load_config(path: str | None) -> dict[str, Any]:
    """The YAML config file as a dict ({} without a file), checked for shape; CliError when it is wrong."""
    if path is None:
        return {}
    file = Path(path)
    if file.is_dir():
        raise CliError(f"--config {path} is a folder; give a YAML file")
    if not file.is_file():
        raise CliError(f"--config: no such file: {path}")
    try:
        import yaml
    except ImportError:
        raise CliError("--config needs PyYAML: pip install pyyaml") from None
    try:
        data = yaml.safe_load(file.read_text(encoding="utf-8"))
    except yaml.YAMLError as error:
        detail = str(error).replace("\n", " ")
        raise CliError(f"--config {path} is not valid YAML: {detail}") from None
    except (OSError, UnicodeDecodeError) as error:
        raise CliError(f"--config {path} cannot be read as a UTF-8 text file ({error_text(error)})") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise CliError(f"--config {path} must be a mapping (gamma, mc, ppo, dqn), got {type(data).__name__}")
    unknown = sorted(str(k) for k in data if k not in ("gamma", *ALGOS) and not is_custom(str(k)))
    if unknown:
        raise CliError(
            f"--config {path}: unknown keys {unknown}; allowed: gamma, {', '.join(ALGOS)} or a module:Class algorithm"
        )
    for algo in _sections(data):
        section = data.get(algo)
        if section is not None and not isinstance(section, dict):
            raise CliError(f"--config {path}: section {algo!r} must be a mapping of settings, got {section!r}")
        bad = [key for key in section or () if not isinstance(key, str)]
        if bad:
            raise CliError(f"--config {path}: the keys of section {algo!r} must be names, got {bad[0]!r}")
    return data


def _sections(config: dict[str, Any]) -> list[str]:
    """The algorithm sections a config may hold: the known names and the module:Class ones it has."""
    return [*ALGOS, *(str(key) for key in config if is_custom(str(key)))]


def check_config(config: dict[str, Any], algos: list[str]) -> float:
    """Validate the merged config (the parts the parent process can check); return gamma."""
    try:
        if isinstance(config["gamma"], (bool, str)):
            raise TypeError  # YAML's true, or a quoted "0.9": not a number
        gamma = float(config["gamma"])
    except (TypeError, ValueError):
        raise CliError(f"config gamma must be a number in (0, 1], got {config['gamma']!r}") from None
    if not 0.0 < gamma <= 1.0:
        raise CliError(f"config gamma must be in (0, 1], got {config['gamma']!r}")
    for algo in _sections(config):
        section = config.get(algo)
        if not isinstance(section, dict):
            raise CliError(f"config section {algo!r} must be a mapping of settings, got {section!r}")
        if algo not in algos:
            continue
        for key, reason in FORBIDDEN_KEYS.items():
            if key in section:
                raise CliError(f"config {algo}.{key} is not allowed: {reason}")
        n_envs = section.get("n_envs", 1)
        if isinstance(n_envs, bool) or not isinstance(n_envs, int) or n_envs < 1:
            raise CliError(f"config {algo}.n_envs must be a positive integer, got {n_envs!r}")
        scale = section.get("reward_scale", 1.0)
        if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not (math.isfinite(scale) and scale > 0):
            raise CliError(f"config {algo}.reward_scale must be a positive number, got {scale!r}")
        if algorithm(algo).tabular and "reward_scale" in section and scale != 1.0:
            raise CliError(f"config {algo}.reward_scale is not supported (Monte Carlo averages the true returns)")
    return gamma


def used_config(config: dict[str, Any], algos: list[str]) -> dict[str, Any]:
    """The part of the config the comparison uses, for the summary."""
    return {"gamma": config["gamma"], **{algo: config[algo] for algo in algos}}
