"""The grid-world Gymnasium env: by default the 4x3 cleaning-robot world of Russell & Norvig."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from envs import rendering
from envs.layout import DEFAULT_OBSTACLES, GridLayout


class GridWorldEnv(gym.Env):
    """A robot on a grid with noisy moves, terminal cells that pay a reward, and a cost per step.

    The default is the 4x3 world: start bottom-left, obstacle at (1, 1), the charging station (0, 3)
    pays +1, the stairs (1, 3) pay -1, every other cell entered pays -0.04; the commanded move happens
    with probability 0.8 and each perpendicular one with 0.1.

    Observations are state indices `row * cols + col` (row 0 at the top) in `Discrete(rows * cols)`;
    actions are 0 UP, 1 RIGHT, 2 DOWN, 3 LEFT. The model is `P[s][a] = [(prob, next_state, reward,
    terminated), ...]` as in Gymnasium's toy-text envs.

    :param rows: number of rows
    :param cols: number of columns
    :param obstacles: (row, col) cells the robot cannot enter
    :param terminals: {(row, col): reward} or (row, col, reward) triples; entering one ends the episode
    :param step_reward: reward for entering any other cell
    :param transition: 4x4 matrix, row = commanded action, column = executed move (UP, RIGHT, DOWN, LEFT)
    :param start: the start cell (row, col); default bottom-left
    :param exploring_starts: start every episode in a uniformly random free, non-terminal cell
    :param render_mode: None, "human" (prints the text picture), "ansi" (returns it) or "rgb_array"
    """

    metadata = {"render_modes": ["human", "ansi", "rgb_array"], "render_fps": 4}

    def __init__(
        self,
        rows: int = 3,
        cols: int = 4,
        obstacles: Iterable = DEFAULT_OBSTACLES,
        terminals: Mapping | Iterable | None = None,
        step_reward: float = -0.04,
        transition: Any = None,
        start: Any = None,
        exploring_starts: bool = False,
        render_mode: str | None = None,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        self.layout = GridLayout(rows, cols, obstacles, terminals, step_reward, transition, start)
        self.exploring_starts = bool(exploring_starts)
        self.render_mode = render_mode
        self.observation_space = spaces.Discrete(self.layout.n_states)
        self.action_space = spaces.Discrete(4)
        self.P = self.layout.transition_model()
        self._cdf = np.cumsum(self.layout.transition, axis=1).tolist()
        self._move = self.layout.move.tolist()
        self._reward_of = self.layout.reward_of.tolist()
        self._is_terminal = self.layout.is_terminal.tolist()
        self.s = self.layout.start_state
        self.lastaction: int | None = None

    @property
    def nrow(self) -> int:
        return self.layout.rows

    @property
    def ncol(self) -> int:
        return self.layout.cols

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[int, dict]:
        super().reset(seed=seed)
        if options and options.get("start") is not None:
            self.s = self.layout.check_start_state(options["start"])
        elif self.exploring_starts:
            self.s = int(self.np_random.choice(self.layout.start_states))
        else:
            self.s = self.layout.start_state
        self.lastaction = None
        if self.render_mode == "human":
            self.render()
        return self.s, {"prob": 1.0}

    def step(self, action: Any) -> tuple[int, float, bool, bool, dict]:
        if not self.action_space.contains(action):
            raise ValueError(f"action {action!r} is not in Discrete(4): use 0 UP, 1 RIGHT, 2 DOWN, 3 LEFT")
        a = int(action)
        if self._is_terminal[self.s]:
            raise RuntimeError("step() called after the episode terminated: call reset() first")
        u = self.np_random.random()
        cdf = self._cdf[a]
        executed = 0
        while executed < 3 and u >= cdf[executed]:
            executed += 1
        self.s = self._move[self.s][executed]
        self.lastaction = a
        if self.render_mode == "human":
            self.render()
        prob = float(self.layout.transition[a, executed])
        return self.s, self._reward_of[self.s], self._is_terminal[self.s], False, {"prob": prob}

    def render(self) -> str | np.ndarray | None:
        if self.render_mode is None:
            gym.logger.warn(
                "You are calling render method without specifying any render mode. "
                'Pass render_mode="ansi", "human" or "rgb_array" at construction.'
            )
            return None
        if self.render_mode == "rgb_array":
            return rendering.rgb(self.layout, self.s)
        text = rendering.ansi(self.layout, self.s)
        if self.render_mode == "ansi":
            return text
        print(text)
        return None
