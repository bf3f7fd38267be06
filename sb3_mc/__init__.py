"""sb3-mc: Monte Carlo prediction and control as Stable-Baselines3 algorithms."""

__version__ = "0.1.0"
