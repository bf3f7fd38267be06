"""A test-only gym package that notes which Ray node makes its env: registers NodeGridWorld4x3-v0, the 4x3 grid
world, whose construction inside a Ray worker writes an empty file named after the worker's node id into the
folder `$SB3_MC_NODE_MARKS` (set on the nodes, not in the driver). Outside Ray it is the 4x3 world and nothing
else.
"""

import os
import sys
from pathlib import Path

import gymnasium as gym

from envs import MAX_EPISODE_STEPS, GridWorldEnv

MARKS = "SB3_MC_NODE_MARKS"


class NodeGridWorld(GridWorldEnv):
    """The 4x3 world; made in a Ray worker of a node where `$SB3_MC_NODE_MARKS` is set, it marks that node."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        folder, ray = os.environ.get(MARKS), sys.modules.get("ray")
        if folder and ray is not None and ray.is_initialized():
            (Path(folder) / ray.get_runtime_context().get_node_id()).touch()


if "NodeGridWorld4x3-v0" not in gym.registry:
    gym.register("NodeGridWorld4x3-v0", entry_point=NodeGridWorld, max_episode_steps=MAX_EPISODE_STEPS)
