"""Greedy loops in deterministic envs: the rest of such an episode is known, so it is not stepped.

In an env whose every transition is certain (its toy-text model `P` has one outcome per state and action:
Taxi-v4, CliffWalking-v1, deterministic mazes), an episode that acts greedily and comes back to a state it has
already been in repeats the steps in between until the time limit cuts it: the next action is the one taken
there before, so the next state is too, and so on. Early in Monte Carlo control most episodes of such an env
are loops of this kind, so most env steps go round loops whose returns are already determined.

`GreedyLoops` finds those episodes as soon as they come back to a state whose loop since then was all greedy,
and works out what the rest would have earned: the loop's rewards repeated until the limit, discounted. The
episode then ends there, as truncated, with that sum added to its last reward (`EpisodeLog.end`'s `tails`), so
that every return of the episode is the one stepping to the limit would have given, and its env starts a new
episode. The returns are those of the greedy policy as it was when the loop was found, held fixed for the rest
of the episode (the textbook's policy is fixed within an episode; a learn loop that updates between episodes
of other envs could have changed it before the limit).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

from sb3_mc.common.episode_log import EpisodeLog
from sb3_mc.common.vec_attrs import first_env_attr

__all__ = ["GreedyLoops", "LoopEnds", "is_deterministic", "loop_tail"]

#: The largest (envs x states) table of last visits kept; beyond it loops are stepped as before.
MAX_VISIT_TABLE = 1 << 24
#: The largest model (states x actions) read to tell whether an env is deterministic.
MAX_MODEL_PAIRS = 1 << 20


def is_deterministic(model: Any, n_states: int) -> bool:
    """Whether a toy-text model `P[s][a] = [(prob, next_state, reward, terminated), ...]` of `n_states` states
    has one certain outcome for every state and action (False for anything else, or a model too large to read)."""
    if not isinstance(model, (Mapping, Sequence)) or len(model) != n_states:
        return False
    pairs = 0
    try:
        for s in range(n_states):
            actions = model[s]
            pairs += len(actions)
            if pairs > MAX_MODEL_PAIRS:
                return False
            for a in range(len(actions)):
                outcomes = actions[a]
                if len(outcomes) != 1 or float(outcomes[0][0]) != 1.0:
                    return False
    except (KeyError, IndexError, TypeError, ValueError):
        return False
    return True


def loop_tail(rewards: np.ndarray, steps: int, gamma: float) -> float:
    """sum over k < steps of gamma**k * rewards[k % len(rewards)]: a loop's rewards repeated for `steps` steps."""
    if steps <= 0:
        return 0.0
    repeated = np.resize(np.asarray(rewards, dtype=np.float64), steps)
    if gamma == 1.0:
        return float(repeated.sum())
    return float(repeated @ gamma ** np.arange(steps, dtype=np.float64))


def resettable_one_by_one(env: Any) -> bool:
    """Whether single envs of this VecEnv can be reset on their own and their episodes stay what the log says:
    SB3's DummyVecEnv and SubprocVecEnv, with no VecEnvWrapper that keeps per-episode state of its own, whose
    envs' Monitor (if any) allows a reset before the episode is done."""
    if not isinstance(env, (DummyVecEnv, SubprocVecEnv)):
        return False
    return first_env_attr(env, "allow_early_resets", True) is not False


@dataclass
class LoopEnds:
    """The episodes a step's loops end (each would have run to the horizon): their envs, the tails to add to
    their last rewards, and their rewards for the logs.

    :param envs: the envs whose running episodes end
    :param tails: gamma times the discounted rest of each episode (added to its last reward)
    :param totals: each episode's undiscounted reward as it would have been at the limit
    """

    envs: np.ndarray
    tails: np.ndarray
    totals: np.ndarray


class GreedyLoops:
    """Finds greedy loops as they close (see the module docstring).

    It keeps, for every env, the log step at which each state was last acted in; a state acted in since the
    env's episode began is a state of this episode.

    :param n_envs: the number of envs
    :param n_states: the number of state indices
    :param horizon: the steps at which an episode is cut (the env's time limit, or the algorithm's cut)
    :param gamma: the discount factor
    """

    def __init__(self, n_envs: int, n_states: int, horizon: int, gamma: float) -> None:
        self.last_visit = np.full((n_envs, n_states), -1, dtype=np.int64)
        self.horizon = horizon
        self.gamma = gamma
        self._envs = np.arange(n_envs)

    @classmethod
    def for_env(cls, env: Any, n_states: int, horizon: int | None, gamma: float) -> GreedyLoops | None:
        """The loop finder for this VecEnv, or None when its loops cannot be skipped: not deterministic by its
        model, no horizon (a loop without one never ends), too large a table, or single envs not resettable."""
        too_large = env.num_envs * n_states > MAX_VISIT_TABLE or n_states * env.action_space.n > MAX_MODEL_PAIRS
        if horizon is None or too_large or not resettable_one_by_one(env):
            return None  # (a model too large to read is not fetched: a SubprocVecEnv would pickle it over)
        if not is_deterministic(first_env_attr(env, "P"), n_states):
            return None
        return cls(env.num_envs, n_states, horizon, gamma)

    def closed(self, log: EpisodeLog, acted: np.ndarray, next_states: np.ndarray, greedy: np.ndarray) -> LoopEnds:
        """The loops closed by the step the log has just appended.

        :param log: the episode log, the step appended and any ended episodes noted
        :param acted: the states the step acted in (one per env)
        :param next_states: the states each env's running episode is in now
        :param greedy: the greedy action of every state
        """
        step = log.t - 1
        self.last_visit[self._envs, acted] = step
        before = self.last_visit[self._envs, next_states]
        candidates = np.flatnonzero(before >= log.start)
        ends: list[tuple[int, float, float]] = []
        for i, first in zip(candidates.tolist(), before[candidates].tolist(), strict=True):
            rows = np.arange(first, log.t) % log.capacity
            if not np.array_equal(log.actions[rows, i], greedy[log.states[rows, i]]):
                continue  # an exploring start or an older greedy action: the loop need not repeat
            length = log.t - int(log.start[i])
            remaining = self.horizon - length
            if remaining <= 0:
                continue
            loop = log.rewards[rows, i].astype(np.float64)
            rest = loop_tail(loop, remaining, self.gamma)
            undiscounted = rest if self.gamma == 1.0 else loop_tail(loop, remaining, 1.0)
            total = float(log.reward_sums(np.array([i]))[0]) + undiscounted
            if not (math.isfinite(rest) and math.isfinite(total)):
                continue
            ends.append((i, self.gamma * rest, total))
        if not ends:
            return LoopEnds(np.zeros(0, dtype=np.int64), np.zeros(0), np.zeros(0))
        envs, tails, totals = zip(*ends, strict=True)
        return LoopEnds(np.array(envs), np.array(tails), np.array(totals))
