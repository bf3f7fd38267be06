"""Grid-world environments for sb3-mc; importing this package registers them with Gymnasium.

- `GridWorld4x3-v0`: the 4x3 cleaning-robot world of Russell & Norvig (fixed layout).
- `GridWorld-v0`: any layout, through `gym.make("GridWorld-v0", rows=..., cols=..., ...)`.

Beside them, two native numpy VecEnvs: `GridWorldVecEnv` (the grid world) and `BlackjackVecEnv` (Gymnasium's
Blackjack-v1 rules, for the millions of hands of Sutton & Barto's blackjack figures), and the exact model of
Blackjack-v1 in `envs.blackjack_model`.

Both ids have a time limit of 1000 steps. `gym.make("envs:GridWorld4x3-v0")` imports this package itself.

The package needs only Gymnasium, numpy and scipy: `import envs`, all a SubprocVecEnv worker needs to know the
ids, loads neither torch nor Stable-Baselines3. The VecEnvs subclass Stable-Baselines3's `VecEnv`, so their
modules (and SB3) are loaded when one of them is first asked for: `from envs import GridWorldVecEnv`.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from gymnasium.envs.registration import register, registry

from envs.grid_world import GridWorldEnv
from envs.layout import ACTION_NAMES, ARROWS, DEFAULT_TRANSITION, GridLayout, ModelArrays

if TYPE_CHECKING:
    from envs.blackjack_vec_env import BlackjackVecEnv
    from envs.vec_env import GridWorldVecEnv

MAX_EPISODE_STEPS = 1000

for _env_id in ("GridWorld4x3-v0", "GridWorld-v0"):
    if _env_id not in registry:
        register(id=_env_id, entry_point="envs.grid_world:GridWorldEnv", max_episode_steps=MAX_EPISODE_STEPS)

#: The names this package gives only when asked for, and the module each one lives in (it imports SB3).
_ON_FIRST_USE = {"GridWorldVecEnv": "envs.vec_env", "BlackjackVecEnv": "envs.blackjack_vec_env"}


def __getattr__(name: str) -> Any:
    """The VecEnvs, imported on first use (PEP 562) so that `import envs` stays free of SB3 and torch."""
    module = _ON_FIRST_USE.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_ON_FIRST_USE))


__all__ = [
    "ACTION_NAMES",
    "ARROWS",
    "BlackjackVecEnv",
    "DEFAULT_TRANSITION",
    "MAX_EPISODE_STEPS",
    "GridLayout",
    "GridWorldEnv",
    "GridWorldVecEnv",
    "ModelArrays",
]
