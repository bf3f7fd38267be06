"""A test-only gym package whose env kills its own process, as the out-of-memory killer would: registers
DyingGridWorld4x3-v0, the 4x3 grid world whose copy seeded with `DYING_SEED` sends SIGKILL to its process at its
first step. With one env per run (`n_envs: 1`) that is the run of seed `DYING_SEED`, each time it is run.
"""

import os
import signal

import gymnasium as gym

from envs import MAX_EPISODE_STEPS, GridWorldEnv

DYING_SEED = 1


class DyingGridWorld(GridWorldEnv):
    """The 4x3 world; seeded with `DYING_SEED`, its next step kills the process it runs in."""

    dying = False

    def reset(self, *, seed=None, options=None):
        if seed is not None:
            self.dying = seed == DYING_SEED
        return super().reset(seed=seed, options=options)

    def step(self, action):
        if self.dying:
            os.kill(os.getpid(), signal.SIGKILL)
        return super().step(action)


if "DyingGridWorld4x3-v0" not in gym.registry:
    gym.register("DyingGridWorld4x3-v0", entry_point=DyingGridWorld, max_episode_steps=MAX_EPISODE_STEPS)
