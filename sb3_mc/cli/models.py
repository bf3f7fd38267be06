"""Saved models for `show`, `evaluate` and `train --policy`: loading one with the env it was trained on."""

from __future__ import annotations

import os
import pickle
from pathlib import Path
from typing import Any

import numpy as np

from sb3_mc.cli.shared import CliError, check_env_id, error_text, import_packages

__all__ = ["learned_policy_and_values", "load_model", "model_file"]


def load_model(path: str, gym_packages: list[str] | None = None) -> tuple[Any, str, dict[str, Any]]:
    """Load a saved MonteCarloControl or MonteCarloPrediction, with the env it was trained on.

    `gym_packages` are imported first, then the ones `train` recorded on the model, so that its env id is known.
    Anything that is not such a model (a folder, a damaged file, another algorithm's) is a one-line CliError.
    """
    import_packages(gym_packages)
    file = model_file(path)  # a missing file is refused before the algorithms (torch) load
    from sb3_mc import MonteCarloControl, MonteCarloPrediction, OffPolicyMonteCarloControl

    errors: list[Exception] = []
    for cls in (MonteCarloControl, OffPolicyMonteCarloControl, MonteCarloPrediction):
        try:
            model = cls.load(file)
        except Exception as error:  # torch, zipfile and json raise many kinds for a file that is not a model
            errors.append(error)
            continue
        env_id = getattr(model, "env_id", None)
        env_kwargs = getattr(model, "env_kwargs", {}) or {}
        if env_id is None:
            raise CliError(f"{path} was not saved by `sb3-mc train` (it does not record its env id)")
        import_packages(getattr(model, "gym_packages", None), origin=f"recorded in {file} by sb3-mc train")
        try:
            check_env_id(env_id)
        except CliError as error:
            raise CliError(f"{file} was trained on an env this process does not know: {error}") from None
        return model, env_id, env_kwargs
    raise CliError(f"{path} is not a saved sb3-mc model ({_load_error(errors[0])})")


def model_file(path: str) -> Path:
    """The file `load` reads for `path` (as SB3: the path, else the path with ".zip"); a CliError if there is none."""
    file = Path(path)
    if not file.exists() and Path(f"{path}.zip").exists():
        file = Path(f"{path}.zip")
    if file.is_dir():
        raise CliError(f"{path} is a folder, not a saved model (the .zip file `sb3-mc train --save` writes)")
    if not file.exists():
        raise CliError(f"no such file: {path}" + ("" if path.endswith(".zip") else f" (nor {path}.zip)"))
    if not os.access(file, os.R_OK):
        raise CliError(f"{path} cannot be read (permission denied)")
    return file


def _load_error(error: Exception) -> str:
    if isinstance(error, pickle.UnpicklingError):  # torch's advice (weights_only=False) would run the file's code
        return "torch cannot read the tensors saved in it (UnpicklingError): it is damaged or was not written by sb3-mc"
    return error_text(error)


def learned_policy_and_values(model: Any) -> tuple[np.ndarray | None, np.ndarray]:
    """A control model's greedy policy and the Q of it, NaN where never visited; a prediction model's V."""
    if not hasattr(model, "greedy_policy"):
        return None, model.values
    policy = model.greedy_policy
    values = model.q_table[np.arange(model.n_states), policy].astype(float)
    values[~model.visited] = np.nan
    return policy, values
