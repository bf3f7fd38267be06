"""What the tests of `MonteCarloControl` share: the worlds they learn on and a model made the same way.

- the 4x3 world of Russell & Norvig (Artificial Intelligence: A Modern Approach, 3rd ed., Figure 17.1;
  `GridWorld4x3-v0`, `GridWorldVecEnv`): 0 1 2 3(+1) / 4 # 6 7(-1) / 8 9 10 11, start 8;
  its optimal policy at gamma = 0.999 is RIGHT on 0-2, UP on 4, 6, 8 and LEFT on 9-11.
- a 1x3 corridor with deterministic moves (`transition=eye(4)`): cells 0, 1 and the terminal 2 (+1); every other
  step pays -0.25 (exactly representable in float32, so the returns below are exact). UP and DOWN bump into the
  edge and stay; RIGHT moves right; LEFT moves left (or stays in 0). With a time limit of 20 steps and a greedy
  policy that starts as "UP everywhere", the episodes can be worked out by hand (see `test_truncated_*` in
  test_mc_control_averaging.py).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from world_facts import CORRIDOR

from envs import GridWorldVecEnv
from sb3_mc import MonteCarloControl

UP, RIGHT, DOWN, LEFT = 0, 1, 2, 3


FREE_4X3 = [0, 1, 2, 4, 6, 8, 9, 10, 11]


def corridor_env(max_episode_steps: int = 20) -> gym.Env:
    return gym.make("GridWorld-v0", max_episode_steps=max_episode_steps, **CORRIDOR)


def make_model(env, **kwargs) -> MonteCarloControl:
    return MonteCarloControl("TabularPolicy", env, **kwargs)


def start_from_up(model: MonteCarloControl) -> MonteCarloControl:
    """Greedy "UP everywhere", and untried actions ranked UP > RIGHT > DOWN > LEFT by their initial Q (no ties).

    The random initial policy and the random tie breaks are replaced by a fixed order, so that the episodes
    of the hand-worked tests below can be worked out by hand. The first return of a pair replaces its initial
    value (sample averages), so the order only matters among actions never tried.
    """
    model.greedy_policy[:] = UP
    model.q_table[:] = -1e-6 * np.arange(model.n_actions)
    return model


def off_greedy_share(model: MonteCarloControl, steps: int = 4_000) -> float:
    watch = ActionsVsGreedy()
    model.learn(steps, callback=watch, reset_num_timesteps=False)
    return watch.off_greedy / watch.taken


def corridor_vec_env() -> GridWorldVecEnv:
    return GridWorldVecEnv(1, max_episode_steps=20, **CORRIDOR)


class ActionsVsGreedy(BaseCallback):
    """Counts the actions taken and how many of them were not the greedy one."""

    def __init__(self) -> None:
        super().__init__()
        self.taken = self.off_greedy = 0

    def _on_step(self) -> bool:
        states = np.asarray(self.locals["states"])
        actions = np.asarray(self.locals["actions"])
        starts = np.asarray(self.locals["self"]._at_start)  # exploring starts are random anyway
        keep = ~starts if starts.shape == actions.shape else np.ones_like(actions, dtype=bool)
        self.taken += int(keep.sum())
        self.off_greedy += int((actions[keep] != self.model.greedy_policy[states[keep]]).sum())
        return True
