from sb3_mc.mc_control.mc_control import MonteCarloControl
from sb3_mc.mc_control.policies import TabularPolicy

__all__ = ["MonteCarloControl", "TabularPolicy"]
