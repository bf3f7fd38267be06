"""The states training never visited: which states count in an env, and the lines `show` and `evaluate` print.

A state no return has reached keeps the random initial greedy action of a control model (and no value): its
action is a guess. `sb3-mc show` marks those states; `sb3-mc evaluate` counts the ones an evaluation meets.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from sb3_mc.common.start_states import agent_states

__all__ = ["VisitRecorder", "decision_states", "unvisited_line"]


def decision_states(env: gym.Env, n_states: int) -> np.ndarray:
    """The state indices where a policy acts, sorted.

    Those of `sb3_mc.common.start_states.agent_states` (grid worlds: the free cells; toy-text envs: the states
    reachable from the env's start without the episode ending; Blackjack-v1: every hand the player can hold);
    every index for other envs.
    """
    try:
        return agent_states(env)
    except (ValueError, TypeError, KeyError, AttributeError):  # neither a grid, a toy-text model nor Blackjack
        return np.arange(n_states)


def _is_control(model: Any) -> bool:
    return hasattr(model, "greedy_policy")


def unvisited_line(model: Any, states: np.ndarray, grid: bool) -> str | None:
    """The line that counts the `states` training never visited (free cells of a grid), or None if it visited all."""
    never = int(np.count_nonzero(~model.visited[states]))
    if never == 0:
        return None
    what = "free cells" if grid else "states"
    consequence = "their actions are guesses" if _is_control(model) else "they have no value estimate"
    return f"{never} of {states.size} {what} were never visited in training; {consequence}"


class VisitRecorder:
    """A `predict` that passes to the model's and notes the states it was asked about (for `evaluate_policy`)."""

    def __init__(self, model: Any) -> None:
        self.model = model
        self.seen = np.zeros(model.n_states, dtype=bool)

    def predict(
        self, observation: Any, state: Any = None, episode_start: Any = None, deterministic: bool = False
    ) -> tuple[np.ndarray, Any]:
        states, _ = self.model.indexer.index(observation)
        self.seen[states] = True
        return self.model.predict(observation, state=state, episode_start=episode_start, deterministic=deterministic)

    def unvisited_line(self) -> str | None:
        """The line that counts the states asked about that training never visited, or None if there were none."""
        met = self.seen & ~self.model.visited
        count = int(np.count_nonzero(met))
        if count == 0:
            return None
        states = "state" if count == 1 else "states"
        if _is_control(self.model):
            consequence = "the model's actions there were guesses"
        else:
            consequence = "the model has no value estimate there"
        return (
            f"the evaluation met {count} {states} never visited in training (of {int(self.seen.sum())} it met): "
            f"{consequence}"
        )
