from sb3_mc.mc_prediction.mc_prediction import MonteCarloPrediction
from sb3_mc.mc_prediction.policies import ValueTablePolicy

__all__ = ["MonteCarloPrediction", "ValueTablePolicy"]
