"""sb3-mc: Monte Carlo prediction and control as Stable-Baselines3 algorithms.

Importing it also registers the grid worlds (`GridWorld4x3-v0`, `GridWorld-v0`), so their ids work in
`MonteCarloControl("TabularPolicy", "GridWorld4x3-v0")`. The algorithms (and with them torch and
Stable-Baselines3) load when one of the names below is first used, so that the command line answers
`--help` and bad input at once.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

import envs  # noqa: F401  (registers the grid-world env ids)

if TYPE_CHECKING:
    from sb3_mc.common.exploring_starts import ExploringStarts
    from sb3_mc.mc_control import MonteCarloControl, TabularPolicy
    from sb3_mc.mc_prediction import MonteCarloPrediction, ValueTablePolicy
    from sb3_mc.off_policy_control import OffPolicyMonteCarloControl

__version__ = "0.1.0"

# The public names and the modules they live in, imported on first use (PEP 562).
_HOMES = {
    "ExploringStarts": "sb3_mc.common.exploring_starts",
    "MonteCarloControl": "sb3_mc.mc_control",
    "MonteCarloPrediction": "sb3_mc.mc_prediction",
    "OffPolicyMonteCarloControl": "sb3_mc.off_policy_control",
    "TabularPolicy": "sb3_mc.mc_control",
    "ValueTablePolicy": "sb3_mc.mc_prediction",
}

__all__ = [
    "ExploringStarts",
    "MonteCarloControl",
    "MonteCarloPrediction",
    "OffPolicyMonteCarloControl",
    "TabularPolicy",
    "ValueTablePolicy",
    "__version__",
]


def __getattr__(name: str) -> Any:
    home = _HOMES.get(name)
    if home is None:
        raise AttributeError(f"module 'sb3_mc' has no attribute {name!r}")
    value = getattr(importlib.import_module(home), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)
