"""A stand-in for a user's own gym package: importing it registers gym-classics2's envs (19Walk-v0, ...).

gym_classics2 registers its envs only when `gym_classics2.register()` is called, and warns on a second call;
a module like this one is what `--gym-packages` (or a `module:EnvId` id) needs to import.
"""

import gym_classics2
import gymnasium as gym

if "19Walk-v0" not in gym.registry:
    gym_classics2.register()
