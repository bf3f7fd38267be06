import sys

from sb3_mc.mc_control import tabular_policy
from sb3_mc.mc_control.mc_control import MonteCarloControl
from sb3_mc.mc_control.tabular_policy import TabularPolicy

# Models saved by version 0.1.0 name their policy class by the module it lived in then.
sys.modules.setdefault("sb3_mc.mc_control.policies", tabular_policy)

__all__ = ["MonteCarloControl", "TabularPolicy"]
