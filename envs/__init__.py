"""Grid-world environments for sb3-mc; importing this package registers them with Gymnasium.

- `GridWorld4x3-v0`: the 4x3 cleaning-robot world of Russell & Norvig (fixed layout).
- `GridWorld-v0`: any layout, through `gym.make("GridWorld-v0", rows=..., cols=..., ...)`.

Beside them, two native numpy VecEnvs: `GridWorldVecEnv` (the grid world) and `BlackjackVecEnv` (Gymnasium's
Blackjack-v1 rules, for the millions of hands of Sutton & Barto's blackjack figures).

Both have a time limit of 1000 steps. `gym.make("envs:GridWorld4x3-v0")` imports this package itself.
"""

from gymnasium.envs.registration import register, registry

from envs.blackjack_vec_env import BlackjackVecEnv
from envs.grid_world import GridWorldEnv
from envs.layout import ACTION_NAMES, ARROWS, DEFAULT_TRANSITION, GridLayout
from envs.vec_env import GridWorldVecEnv

MAX_EPISODE_STEPS = 1000

for _env_id in ("GridWorld4x3-v0", "GridWorld-v0"):
    if _env_id not in registry:
        register(id=_env_id, entry_point="envs.grid_world:GridWorldEnv", max_episode_steps=MAX_EPISODE_STEPS)

__all__ = [
    "ACTION_NAMES",
    "ARROWS",
    "BlackjackVecEnv",
    "DEFAULT_TRANSITION",
    "MAX_EPISODE_STEPS",
    "GridLayout",
    "GridWorldEnv",
    "GridWorldVecEnv",
]
