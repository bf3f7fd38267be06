"""The geometry and transition model of a grid world.

One validated description of a world, shared by the scalar env (`GridWorldEnv`) and the vectorized
one (`GridWorldVecEnv`), so both follow exactly the same rules and expose the same model.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

ACTION_NAMES = ("UP", "RIGHT", "DOWN", "LEFT")
ARROWS = ("^", ">", "v", "<")
MOVES = ((-1, 0), (0, 1), (1, 0), (0, -1))

#: Row = commanded action, column = executed move: 0.8 as commanded, 0.1 for each perpendicular move.
DEFAULT_TRANSITION = (
    (0.8, 0.1, 0.0, 0.1),
    (0.1, 0.8, 0.1, 0.0),
    (0.0, 0.1, 0.8, 0.1),
    (0.1, 0.0, 0.1, 0.8),
)
DEFAULT_OBSTACLES = ((1, 1),)
DEFAULT_TERMINALS = {(0, 3): 1.0, (1, 3): -1.0}

FREE, OBSTACLE, TERMINAL = 0, 1, 2

Cell = tuple[int, int]


def _as_cell(value: Any, what: str) -> Cell:
    try:
        row, col = value
        return int(row), int(col)
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be a (row, col) pair, got {value!r}") from None


def _parse_terminals(terminals: Mapping | Iterable | None) -> dict[Cell, float]:
    """Accept {(row, col): reward} or an iterable of (row, col, reward) triples (JSON-friendly)."""
    if terminals is None:
        return dict(DEFAULT_TERMINALS)
    items = terminals.items() if isinstance(terminals, Mapping) else None
    parsed: dict[Cell, float] = {}
    if items is not None:
        for cell, reward in items:
            parsed[_as_cell(cell, "a terminal cell")] = float(reward)
        return parsed
    for entry in terminals:
        try:
            row, col, reward = entry
        except (TypeError, ValueError):
            raise ValueError(
                f"terminals must be a mapping {{(row, col): reward}} or (row, col, reward) triples, got {entry!r}"
            ) from None
        parsed[(int(row), int(col))] = float(reward)
    return parsed


def _alias_tables(probs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Walker's alias tables for each row of `probs` (rows sum to 1).

    Sampling row `a` is then: draw u in [0, 4), k = floor(u), keep k if frac(u) < keep[a, k] else alias[a, k].
    Exact for any probabilities, and a handful of array operations for a whole batch.
    """
    n_rows, n = probs.shape
    keep = np.ones((n_rows, n))
    alias = np.tile(np.arange(n), (n_rows, 1))
    for a in range(n_rows):
        scaled = probs[a] * n
        small = [k for k in range(n) if scaled[k] < 1.0]
        large = [k for k in range(n) if scaled[k] >= 1.0]
        while small and large:
            s, g = small.pop(), large.pop()
            keep[a, s] = scaled[s]
            alias[a, s] = g
            scaled[g] -= 1.0 - scaled[s]
            (small if scaled[g] < 1.0 else large).append(g)
        for k in small + large:
            keep[a, k] = 1.0
    return keep, alias


class GridLayout:
    """A validated grid world: cells, rewards, the noisy move model and the derived lookup tables.

    States are numbered `row * cols + col`, row 0 at the top. Actions 0 UP, 1 RIGHT, 2 DOWN, 3 LEFT.
    A move into the edge or an obstacle leaves the robot where it is; the reward of a step is the reward
    of the cell entered (`step_reward`, or the terminal's reward, which ends the episode).
    """

    def __init__(
        self,
        rows: int = 3,
        cols: int = 4,
        obstacles: Iterable = DEFAULT_OBSTACLES,
        terminals: Mapping | Iterable | None = None,
        step_reward: float = -0.04,
        transition: Any = None,
        start: Any = None,
    ) -> None:
        if isinstance(rows, bool) or not isinstance(rows, (int, np.integer)) or rows < 1:
            raise ValueError(f"rows must be a positive integer, got {rows!r}")
        if isinstance(cols, bool) or not isinstance(cols, (int, np.integer)) or cols < 1:
            raise ValueError(f"cols must be a positive integer, got {cols!r}")
        self.rows, self.cols = int(rows), int(cols)
        self.obstacles = frozenset(_as_cell(c, "an obstacle") for c in (obstacles or ()))
        self.terminals = _parse_terminals(terminals)
        self.step_reward = float(step_reward)
        if not np.isfinite(self.step_reward):
            raise ValueError(f"step_reward must be a finite number, got {step_reward!r}")
        self.start = (self.rows - 1, 0) if start is None else _as_cell(start, "start")
        self.transition = self._check_transition(DEFAULT_TRANSITION if transition is None else transition)
        self._check_cells()
        self._build_tables()

    # ----------------------------------------------------------------------------------- validation
    def _inside(self, cell: Cell) -> bool:
        return 0 <= cell[0] < self.rows and 0 <= cell[1] < self.cols

    def _check_cells(self) -> None:
        size = f"the {self.rows}x{self.cols} grid (rows 0..{self.rows - 1}, cols 0..{self.cols - 1})"
        for cell in sorted(self.obstacles):
            if not self._inside(cell):
                raise ValueError(f"obstacle {cell} is outside {size}")
        for cell, reward in self.terminals.items():
            if not self._inside(cell):
                raise ValueError(f"terminal {cell} is outside {size}")
            if cell in self.obstacles:
                raise ValueError(f"cell {cell} cannot be both an obstacle and a terminal")
            if not np.isfinite(reward):
                raise ValueError(f"terminal {cell} has a non-finite reward {reward!r}")
        if not self._inside(self.start):
            raise ValueError(f"start {self.start} is outside {size}")
        if self.start in self.obstacles:
            raise ValueError(f"start {self.start} is on an obstacle")
        if self.start in self.terminals:
            raise ValueError(f"start {self.start} is on a terminal cell")

    @staticmethod
    def _check_transition(transition: Any) -> np.ndarray:
        try:
            matrix = np.array(transition, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError("transition must be a 4x4 matrix of probabilities (commanded x executed)") from None
        if matrix.shape != (4, 4):
            raise ValueError(
                f"transition must have shape (4, 4) (commanded action x executed move), got {matrix.shape}"
            )
        if not np.all(np.isfinite(matrix)) or np.any(matrix < 0):
            raise ValueError("transition probabilities must be finite and non-negative")
        sums = matrix.sum(axis=1)
        bad = np.flatnonzero(np.abs(sums - 1.0) > 1e-9)
        if bad.size:
            a = int(bad[0])
            raise ValueError(
                f"transition row {a} ({ACTION_NAMES[a]}) sums to {sums[a]:.6g}: every row must be a "
                "probability distribution over the executed moves UP, RIGHT, DOWN, LEFT"
            )
        return matrix

    # ------------------------------------------------------------------------------- derived tables
    def _build_tables(self) -> None:
        rows, cols = self.rows, self.cols
        n = rows * cols
        self.n_states, self.n_actions = n, 4
        kind = np.full(n, FREE, dtype=np.int8)
        reward = np.full(n, self.step_reward)
        for r, c in self.obstacles:
            kind[r * cols + c] = OBSTACLE
            reward[r * cols + c] = 0.0
        for (r, c), value in self.terminals.items():
            kind[r * cols + c] = TERMINAL
            reward[r * cols + c] = value
        self.kind = kind
        self.is_terminal = kind == TERMINAL
        self.reward_of = reward
        self.start_state = self.start[0] * cols + self.start[1]
        self.start_states = np.flatnonzero(kind == FREE)

        move = np.repeat(np.arange(n)[:, None], 4, axis=1)
        for s in np.flatnonzero(kind == FREE):
            r, c = divmod(int(s), cols)
            for d, (dr, dc) in enumerate(MOVES):
                target = (r + dr, c + dc)
                if self._inside(target) and target not in self.obstacles:
                    move[s, d] = target[0] * cols + target[1]
        self.move = move
        self.alias_keep, self.alias_to = _alias_tables(self.transition)

    def cell(self, state: int) -> Cell:
        """(row, col) of a state index."""
        return divmod(int(state), self.cols)

    def state(self, cell: Cell) -> int:
        """State index of a (row, col) cell."""
        return cell[0] * self.cols + cell[1]

    def check_start_state(self, state: Any) -> int:
        """A valid start index (free, non-terminal cell) or a ValueError saying which are allowed."""
        valid_type = isinstance(state, (int, np.integer)) and not isinstance(state, (bool, np.bool_))
        index = int(state) if valid_type else -1
        if index not in set(self.start_states.tolist()):
            raise ValueError(
                f"start state {state!r} is not a free, non-terminal cell index; allowed: {self.start_states.tolist()}"
            )
        return index

    def transition_model(self) -> dict[int, dict[int, list[tuple[float, int, float, bool]]]]:
        """The model in Gymnasium toy-text form: P[s][a] = [(prob, next_state, reward, terminated), ...].

        Terminal and obstacle cells are absorbing with reward 0, as in FrozenLake.
        """
        model: dict[int, dict[int, list[tuple[float, int, float, bool]]]] = {}
        for s in range(self.n_states):
            model[s] = {}
            for a in range(4):
                if self.kind[s] != FREE:
                    model[s][a] = [(1.0, s, 0.0, True)]
                    continue
                outcomes = []
                for d in range(4):
                    p = float(self.transition[a, d])
                    if p > 0.0:
                        nxt = int(self.move[s, d])
                        outcomes.append((p, nxt, float(self.reward_of[nxt]), bool(self.is_terminal[nxt])))
                model[s][a] = outcomes
        return model

    def sample_moves(self, states: np.ndarray, actions: np.ndarray, uniform4: np.ndarray) -> np.ndarray:
        """Next states of a batch: `uniform4` holds one draw in [0, 4) per element (alias sampling)."""
        k = uniform4.astype(np.intp)
        flat = actions * 4 + k
        executed = np.where(uniform4 - k < self.alias_keep.ravel()[flat], k, self.alias_to.ravel()[flat])
        return self.move.ravel()[states * 4 + executed]

    def kwargs(self) -> dict[str, Any]:
        """The constructor arguments that rebuild this layout (JSON-friendly)."""
        return {
            "rows": self.rows,
            "cols": self.cols,
            "obstacles": [list(c) for c in sorted(self.obstacles)],
            "terminals": [[r, c, v] for (r, c), v in sorted(self.terminals.items())],
            "step_reward": self.step_reward,
            "transition": self.transition.tolist(),
            "start": list(self.start),
        }
