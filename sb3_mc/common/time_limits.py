"""How long an episode may run before Monte Carlo learns from it as truncated: the env's own limit, or ours.

Monte Carlo learns only from episodes that end. In an env without a time limit (CliffWalking-v1, mazes,
windy grid worlds) a deterministic greedy policy that loops never ends its episode, and learning stalls. So
`max_episode_steps="auto"` cuts an episode of such an env after `AUTO_STEPS_PER_STATE` steps per state (a
policy that reaches its goal needs far fewer: a shortest path visits each state at most once) and learns
from the cut as from a time limit. The return of a loop is what drives the greedy policy out of it (a cost
per step makes it bad; with rewards of 0 the actions tried in the loop lose their place to untried ones).
An env that has a time limit of its own keeps it and is not cut. Evaluation envs made by the command line
get a TimeLimit of the same length (`with_time_limit`), so that evaluating a looping policy ends too.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.wrappers import TimeLimit

from sb3_mc.common.vec_attrs import first_env_attr

AUTO_STEPS_PER_STATE = 2
AUTO_MIN_STEPS = 100
AUTO_MAX_STEPS = 10_000


def env_time_limit(env: Any) -> int | None:
    """The time limit of a VecEnv's episodes, or None when it has none (or does not say).

    A native VecEnv states it as its own `max_episode_steps`; the envs of a DummyVecEnv or SubprocVecEnv have
    it in their `TimeLimit` wrapper (what `gym.make` adds for an id registered with `max_episode_steps`).
    """
    limit = getattr(env, "max_episode_steps", None)
    if limit is None:
        limit = first_env_attr(env, "_max_episode_steps")
    if isinstance(limit, (int, np.integer)) and not isinstance(limit, bool) and limit > 0:
        return int(limit)
    return None


def auto_steps(n_states: int) -> int:
    """The "auto" cut: `AUTO_STEPS_PER_STATE` steps per state, within [AUTO_MIN_STEPS, AUTO_MAX_STEPS]."""
    return int(np.clip(AUTO_STEPS_PER_STATE * n_states, AUTO_MIN_STEPS, AUTO_MAX_STEPS))


def with_time_limit(env: gym.Env) -> gym.Env:
    """`env` with a TimeLimit of `auto_steps` if it has none: an evaluation of a looping policy must end too."""
    wrapped = env
    while isinstance(wrapped, gym.Wrapper):
        if getattr(wrapped, "_max_episode_steps", None) is not None:  # a TimeLimit (RL Zoo replaces the class)
            return env
        wrapped = wrapped.env
    if env.spec is not None and env.spec.max_episode_steps is not None:
        return env
    from sb3_mc.common.tabular_spaces import StateIndexer

    return TimeLimit(env, max_episode_steps=auto_steps(StateIndexer(env.observation_space).n_states))


def episode_cut(setting: int | str | None, env: Any, n_states: int) -> int | None:
    """The number of steps after which a running episode is learnt from as truncated (None: never)."""
    if setting != "auto":
        return setting  # type: ignore[return-value]
    if env_time_limit(env) is not None:
        return None
    return auto_steps(n_states)
