"""The grid-world Gymnasium env: by default the 4x3 cleaning-robot world of Russell & Norvig."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from envs import rendering
from envs.checks import check_flag, check_seed, is_integer
from envs.layout import DEFAULT_OBSTACLES, GridLayout, ModelArrays
from envs.memory import check_fits

ACTIONS = "an integer 0-3 (0 UP, 1 RIGHT, 2 DOWN, 3 LEFT; numpy integers are fine, bools and floats are not)"


def check_action(action: Any) -> int:
    """`action` as an int 0-3: a Python or numpy integer, or a 0-d integer array; anything else is refused.

    Stricter than `Discrete(4).contains`, which takes True as 1: a bool is no action, nor is 1.0.
    """
    if type(action) is int or is_integer(action):  # the first test is the fast path of the common case
        a = int(action)
    elif isinstance(action, np.ndarray) and action.shape == () and action.dtype.kind in "iu":
        a = int(action)
    else:
        a = -1
    if not 0 <= a < 4:
        raise ValueError(f"action must be {ACTIONS}, got {action!r}")
    return a


def check_reset_options(options: Any, layout: GridLayout) -> int | None:
    """The start state asked for by `reset(options=...)` (None: none): a dict with only the key "start"."""
    if options is None:
        return None
    if not isinstance(options, Mapping) or set(options) - {"start"}:
        raise ValueError(
            f"options must be None or a dict whose only key is 'start' (a free, non-terminal cell index), "
            f"got {options!r}"
        )
    start = options.get("start")
    return None if start is None else layout.check_start_state(start)


class GridWorldEnv(gym.Env):
    """A robot on a grid with noisy moves, terminal cells that pay a reward, and a cost per step.

    The default is the 4x3 world: start bottom-left, obstacle at (1, 1), the charging station (0, 3)
    pays +1, the stairs (1, 3) pay -1, every other cell entered pays -0.04; the commanded move happens
    with probability 0.8 and each perpendicular one with 0.1.

    Observations are state indices `row * cols + col` (row 0 at the top) in `Discrete(rows * cols)`;
    actions are the integers 0 UP, 1 RIGHT, 2 DOWN, 3 LEFT (Python or numpy integers; not True, not 1.0).
    The model is `P[s][a] = [(prob, next_state, reward, terminated), ...]` as in Gymnasium's toy-text envs,
    made on first use; `model_arrays()` gives the same model as numpy arrays, for solvers of large grids.

    Every argument is checked (`ValueError` naming it) before anything is built; cells are pairs of integers,
    rewards numbers with |reward| <= 1e20 (`envs.checks.REWARD_LIMIT`), and a grid whose tables (or, when
    asked for, whose `P`) would not fit in half of the memory available is refused with the bytes it needs.

    :param rows: number of rows
    :param cols: number of columns
    :param obstacles: (row, col) cells the robot cannot enter (one listed twice is one obstacle)
    :param terminals: {(row, col): reward} or (row, col, reward) triples; entering one ends the episode (a cell
        listed twice must have one reward)
    :param step_reward: reward for entering any other cell
    :param transition: 4x4 matrix, row = commanded action, column = executed move (UP, RIGHT, DOWN, LEFT)
    :param start: the start cell (row, col); default bottom-left
    :param exploring_starts: True or False: start every episode in a uniformly random free, non-terminal cell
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
        self.exploring_starts = check_flag(exploring_starts, "exploring_starts")
        self.layout = GridLayout(rows, cols, obstacles, terminals, step_reward, transition, start)
        rendering.check_picture_fits(self.layout, render_mode)
        self.render_mode = render_mode
        self.observation_space: spaces.Discrete = spaces.Discrete(self.layout.n_states)
        self.action_space: spaces.Discrete = spaces.Discrete(4)
        self._model: dict | None = None
        self._cdf = np.cumsum(self.layout.transition, axis=1).tolist()
        self._move = self.layout.move
        self._reward_of = self.layout.reward_of
        self._is_terminal = self.layout.is_terminal
        self.s = self.layout.start_state
        self.lastaction: int | None = None

    @property
    def P(self) -> dict[int, dict[int, list[tuple[float, int, float, bool]]]]:
        """The toy-text model `P[s][a] = [(prob, next_state, reward, terminated), ...]`, made on first use.

        Made lazily because it is Python objects, hundreds of bytes per state-action, where the layout's numpy
        tables that the env steps with take about 50 bytes per state: a large grid is cheap until its model is
        asked for, and a model that would not fit in memory is refused then, with the bytes it needs.
        """
        if self._model is None:
            layout = self.layout
            check_fits(
                f"P, the toy-text model of the {layout.rows}x{layout.cols} grid (rows={layout.rows}, "
                f"cols={layout.cols}: {layout.n_states:,} states as Python dicts; env.model_arrays() gives the same "
                "model as numpy arrays, and the tables env.layout.move, env.layout.transition, env.layout.reward_of "
                "and env.layout.is_terminal hold it too),",
                layout.model_bytes(),
                layout.model_bytes() / layout.n_states,
                "states (rows * cols) for a model",
            )
            self._model = layout.transition_model()
        return self._model

    @P.setter
    def P(self, model: dict) -> None:
        self._model = model

    def model_arrays(self) -> ModelArrays | None:
        """The model as numpy arrays, ``(next_states, probs, rewards)``, or None when `P` is what counts.

        The contract, which any env may follow to give a solver its model without the Python objects of `P`:

        - ``next_states`` (S, A, K) integers (or an array broadcasting to that shape), ``probs`` (S, A, K) floats:
          from state ``s`` under action ``a`` the episode moves to ``next_states[s, a, k]`` and goes on with
          probability ``probs[s, a, k]``; the rest of the mass, ``1 - probs[s, a].sum()``, ends it (the value after
          the end is 0). A probability 0 is no outcome; a next state may repeat (its probabilities add up).
        - ``rewards`` (S, A): the expected immediate reward of each pair, terminating transitions included.
        - None: the arrays would not be this env's model, because `P` was set (or already built, and may have
          been changed) or a subclass redefines `P`; read `P` then.

        Here the arrays are built from `layout` (`GridLayout.model_arrays`) and describe exactly the `P` this env
        would build: S = rows * cols, A = K = 4 (one outcome per executed move).
        """
        if type(self).P is not GridWorldEnv.P or self._model is not None:
            return None
        return self.layout.model_arrays()

    @property
    def nrow(self) -> int:
        return self.layout.rows

    @property
    def ncol(self) -> int:
        return self.layout.cols

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[int, dict]:
        """A new episode: in `options["start"]` if given, else a random free cell with exploring starts, else the start.

        The seed and the options are checked before anything changes (ValueError naming them).
        """
        seed = check_seed(seed)
        start = check_reset_options(options, self.layout)
        super().reset(seed=seed)
        if start is not None:
            self.s = start
        elif self.exploring_starts:
            self.s = int(self.np_random.choice(self.layout.start_states))
        else:
            self.s = self.layout.start_state
        self.lastaction = None
        if self.render_mode == "human":
            self.render()
        return self.s, {"prob": 1.0}

    def placeable_starts(self) -> np.ndarray:
        """The free, non-terminal cells: where `place_start` and `reset(options={"start": ...})` can start."""
        return self.layout.start_states.copy()

    def place_start(self, start: Any) -> int:
        """Put the robot in cell `start` now, for an episode that has just been reset (a learner that chooses its
        starts after a VecEnv's own reset, which takes no options); the new observation.

        :param start: a free, non-terminal cell index (a ValueError names what is allowed otherwise)
        """
        self.s = self.layout.check_start_state(start)
        self.lastaction = None
        return self.s

    def step(self, action: Any) -> tuple[int, float, bool, bool, dict]:
        a = check_action(action)
        if self._is_terminal.item(self.s):
            raise RuntimeError("step() called after the episode terminated: call reset() first")
        u = self.np_random.random()
        cdf = self._cdf[a]
        executed = 0
        while executed < 3 and u >= cdf[executed]:
            executed += 1
        self.s = self._move.item(self.s, executed)
        self.lastaction = a
        if self.render_mode == "human":
            self.render()
        prob = float(self.layout.transition[a, executed])
        return self.s, self._reward_of.item(self.s), self._is_terminal.item(self.s), False, {"prob": prob}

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
