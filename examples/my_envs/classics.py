"""gym-classics2's envs by name: `--gym-packages my_envs.classics` (importing gym_classics2 registers nothing)."""

import gym_classics2
import gymnasium as gym

if "19Walk-v0" not in gym.registry:
    gym_classics2.register()
