"""Episodes that run too long are cut (`max_episode_steps`, see `sb3_mc.common.time_limits`), episodes whose
rest is known are ended without stepping it (control's greedy loops), and truncated episodes that are not learnt
from (`learn_from_truncated=False`) are counted, with a warning when most are."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm

from sb3_mc.common.tabular_spaces import copy_observations, set_observation
from sb3_mc.common.user_warnings import warn

__all__ = ["LongEpisodeCuts"]


class LongEpisodeCuts(BaseAlgorithm):
    """The part of `TabularMonteCarlo` that cuts long episodes (not used on its own). The learn loop calls
    `_cut_long_episodes` once the log may hold an episode of the cut's length (`EpisodeLog.may_have_reached`),
    so that no step pays for the check."""

    n_states: int
    _log: Any
    _episodes_seen: int
    _long_episode_warned: bool
    _can_reset_envs: bool
    _truncated_dropped: int
    _long_cuts: int
    _poisoned: Any

    _drop_poisoned: Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]  # of NonfiniteRewards

    if TYPE_CHECKING:  # declared only: the algorithm's own property is the one used

        @property
        def visited(self) -> np.ndarray: ...

    def _cut_long_episodes(self, limit: int, new_obs: Any) -> tuple[np.ndarray, Any]:
        """End running episodes of `limit` steps as truncated there (for `_run` to learn from at once, and in the
        logs as the env's Monitor counts an episode), and start new episodes in their envs.

        The envs are reset one by one where the VecEnv allows it (`env_method("reset")`: DummyVecEnv,
        SubprocVecEnv), so that a start-randomising env starts anew; elsewhere the env goes on from where it is.
        Either way the next step is an episode start for action selection (with exploring starts its action is
        random), which breaks the loop of a deterministic greedy policy. Returns (mask of the envs cut, the
        observations with the reset envs' first ones).
        """
        envs = np.flatnonzero(self._log.lengths() >= limit)
        if not self._long_episode_warned:
            self._long_episode_warned = True
            warn(
                f"{type(self).__name__}: an episode has run {limit} steps without ending (the env has no time limit "
                "of its own and the policy loops): it is learnt from as an episode truncated there, and the env "
                "starts a new one. This is expected early in training; to choose the cut, give the env a time limit "
                "(gym.make(id, max_episode_steps=N), gymnasium.wrappers.TimeLimit, or on the command line --env-kwargs "
                "'{\"max_episode_steps\": N}') or set the algorithm's max_episode_steps",
            )
        self._long_cuts += envs.size
        return self._end_as_truncated(
            envs, new_obs, totals=self._log.reward_sums(envs), lengths=self._log.lengths()[envs]
        )

    def _end_as_truncated(
        self,
        envs: np.ndarray,
        new_obs: Any,
        tails: np.ndarray | None = None,
        totals: np.ndarray | None = None,
        lengths: np.ndarray | None = None,
    ) -> tuple[np.ndarray, Any]:
        """End the running episodes of `envs` now, as truncated, and start new episodes in their envs.

        `tails` go to `EpisodeLog.end` (the discounted rest of episodes not stepped to their end). With `totals`
        and `lengths` (each episode's reward and length as they would have been), the episodes are counted in
        the logs as the env's Monitor would have counted them. Returns (mask of the envs ended, the
        observations with the reset envs' first ones).
        """
        assert self.ep_info_buffer is not None  # made by _setup_learn
        self._episodes_seen += envs.size
        if totals is not None and lengths is not None:
            self._episode_num += envs.size
            seconds = round((time.time_ns() - self.start_time) / 1e9, 6)
            for total, length in zip(totals.tolist(), lengths.tolist(), strict=True):
                self.ep_info_buffer.append({"r": round(total, 6), "l": int(length), "t": seconds})
        if tails is not None:
            tails = tails[~self._poisoned[envs]]
        kept, truncated = self._drop_poisoned(envs, np.ones(envs.size, dtype=bool))
        self._log.end(kept, truncated, tails)
        new_obs = self._reset_envs(envs, new_obs)
        ended = np.zeros(self._log.n_envs, dtype=bool)
        ended[envs] = True
        return ended, new_obs

    def _reset_envs(self, envs: np.ndarray, obs: Any) -> Any:
        """Reset single envs of the VecEnv where it allows it; the observations with their new first ones."""
        if not self._can_reset_envs:
            return obs
        assert self.env is not None  # called while learning
        try:
            results = self.env.env_method("reset", indices=envs.tolist())
        except (AttributeError, NotImplementedError, RuntimeError, TypeError, ValueError) as error:
            self._can_reset_envs = False  # (SB3's Monitor with allow_early_resets=False raises a RuntimeError)
            warn(
                f"{type(self).__name__}: the VecEnv refused to reset one of its envs ({type(error).__name__}: "
                f"{error}); episodes that sb3-mc ends early now go on from where their env is, as the first of "
                "a new episode"
            )
            return obs
        obs = copy_observations(obs)
        for i, result in zip(envs.tolist(), results, strict=True):
            first = result[0] if isinstance(result, tuple) and len(result) == 2 else result
            set_observation(obs, i, first)
        return obs

    def _warn_if_truncations_dropped(self, episodes: int) -> None:
        """Once per model: most episodes of a `learn` were cut and, with learn_from_truncated=False, thrown away."""
        dropped = self._truncated_dropped
        if getattr(self, "_truncations_warned", False) or dropped == 0 or 2 * dropped < episodes:
            return
        self._truncations_warned = True
        warn(
            f"{type(self).__name__}: {dropped} of the {episodes} episodes of this learn() were cut by a time limit "
            f"and, with learn_from_truncated=False, not learnt from ({int(self.visited.sum())} of {self.n_states} "
            "states visited so far). Set learn_from_truncated=True to learn from them as if they had ended where "
            "they were cut, or give the env a longer time limit"
        )
