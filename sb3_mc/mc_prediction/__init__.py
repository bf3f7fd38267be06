import sys

from sb3_mc.mc_prediction import value_table_policy
from sb3_mc.mc_prediction.mc_prediction import MonteCarloPrediction
from sb3_mc.mc_prediction.value_table_policy import ValueTablePolicy

# Models saved by version 0.1.0 name their policy class by the module it lived in then.
sys.modules.setdefault("sb3_mc.mc_prediction.policies", value_table_policy)

__all__ = ["MonteCarloPrediction", "ValueTablePolicy"]
