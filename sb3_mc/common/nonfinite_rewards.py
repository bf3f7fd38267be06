"""What a NaN or infinite reward does (`nonfinite_rewards`): "raise" where it enters, or "skip" its episode.

A non-finite reward would make every value of its episode non-finite for good. The learn loop calls
`_nonfinite_rewards` only for a step whose rewards are not all finite (one `isfinite` test per step), and
`_drop_poisoned` when episodes end, so that a skipped episode never reaches the tables.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm

from sb3_mc.common.hyperparameters import HyperparameterError
from sb3_mc.common.user_warnings import warn

__all__ = ["NONFINITE_REWARD_MODES", "NonfiniteRewards", "check_nonfinite_rewards"]

NONFINITE_REWARD_MODES = ("raise", "skip")


def check_nonfinite_rewards(value: Any) -> str:
    """Either "raise" or "skip"."""
    if not (isinstance(value, str) and value in NONFINITE_REWARD_MODES):
        raise HyperparameterError(
            f"nonfinite_rewards must be 'raise' (refuse a NaN or infinite reward) or 'skip' (do not learn from "
            f"its episode), got {value!r}"
        )
    return value


class NonfiniteRewards(BaseAlgorithm):
    """The part of `TabularMonteCarlo` that handles non-finite rewards (not used on its own); its `_poisoned` mask
    marks the running episodes that had one."""

    nonfinite_rewards: str
    indexer: Any
    _log: Any
    _action_start: int
    _nonfinite_warned: bool
    _poisoned: Any  # a bool per env, set up by learn

    def _nonfinite_rewards(self, rewards: np.ndarray, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """A NaN or infinite reward: refuse it where it enters (the tables stay as they are), or skip its episode.

        As SB3's VecCheckNan does, the error names where it came from: the env, its state, the action and the
        step of the episode. With `nonfinite_rewards="skip"` the episode is not learnt from, with a warning.
        """
        bad = np.flatnonzero(~np.isfinite(rewards))
        i = int(bad[0])
        step = int(self._log.lengths()[i]) + 1
        action = int(actions[i]) + self._action_start
        state = self.indexer.observation(int(states[i]))
        where = (
            f"env {i} returned the reward {float(rewards[i])!r} at step {step} of an episode, after action {action} "
            f"in state {state!r} ({bad.size} env(s) did)"
        )
        if self.nonfinite_rewards == "raise":
            raise ValueError(
                f"{where}: a non-finite reward would make every value of the episode non-finite for good; nothing "
                "of this episode was learnt. Fix the env, or pass nonfinite_rewards='skip' to learn without such "
                "episodes"
            )
        if not self._nonfinite_warned:
            self._nonfinite_warned = True
            warn(f"{where}: its episode is not learnt from (nonfinite_rewards='skip')")
        self._poisoned[bad] = True
        return np.where(np.isfinite(rewards), rewards, 0.0).astype(rewards.dtype, copy=False)

    def _drop_poisoned(self, envs: np.ndarray, truncated: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Forget the ending episodes that had a non-finite reward; the others, with their truncation flags."""
        poisoned = self._poisoned[envs]
        if not poisoned.any():
            return envs, truncated
        self._log.drop(envs[poisoned])
        self._poisoned[envs[poisoned]] = False
        return envs[~poisoned], truncated[~poisoned]
