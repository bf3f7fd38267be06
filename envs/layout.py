"""The geometry and transition model of a grid world.

One validated description of a world, shared by the scalar env (`GridWorldEnv`) and the vectorized
one (`GridWorldVecEnv`), so both follow exactly the same rules and expose the same model.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from itertools import repeat
from typing import Any, NamedTuple

import numpy as np

from envs.checks import check_number, check_reward, is_integer
from envs.memory import check_fits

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

#: Bytes per state of the layout's tables (`kind`, `reward_of`, `move`, ...) at their peak while built,
#: measured with tracemalloc (about 100) and rounded up.
TABLE_BYTES_PER_STATE = 128

#: Bytes of the toy-text model `P` (Python dicts, lists, tuples and floats), measured with tracemalloc: per
#: state (its dict and four lists) and per outcome (a tuple and its floats), rounded up.
MODEL_BYTES_PER_STATE = 700
MODEL_BYTES_PER_OUTCOME = 200

#: Peak bytes per state while `model_arrays()` is built and a solver makes its sparse matrix from it (762 with
#: tracemalloc), rounded up.
ARRAY_MODEL_BYTES_PER_STATE = 800

Cell = tuple[int, int]


class ModelArrays(NamedTuple):
    """A finite MDP as numpy arrays, the form `model_arrays()` gives (S states, A actions, K outcomes per pair).

    The value after a terminating transition is 0, so only what continues is listed: from state ``s`` under
    action ``a`` the episode moves to ``next_states[s, a, k]`` and goes on with probability ``probs[s, a, k]``;
    the rest of the mass, ``1 - probs[s, a].sum()``, ends the episode. An outcome of probability 0 is no
    outcome, and one next state may appear in several outcomes of a pair (their probabilities add up).
    """

    #: (S, A, K) integer next states, or an array that broadcasts to that shape (a read-only view is fine)
    next_states: np.ndarray
    #: (S, A, K) float probabilities of moving to that next state and continuing
    probs: np.ndarray
    #: (S, A) float expected immediate reward of each pair, terminating transitions included
    rewards: np.ndarray


_CELL = "a (row, col) cell of integers (numpy integers are fine; floats, bools and strings are not)"


def _as_cell(value: Any, name: str) -> Cell:
    """`value` as a (row, col) pair of ints, or a ValueError naming the argument `name` it came from."""
    parts: tuple = ()
    if not isinstance(value, (str, bytes)) and isinstance(value, Iterable):
        try:
            parts = tuple(value)
        except TypeError:  # a 0-d array
            parts = ()
    if len(parts) != 2 or not all(is_integer(v) for v in parts):
        raise ValueError(f"{name}: {value!r} is not {_CELL}")
    return int(parts[0]), int(parts[1])


def _entries(value: Any, name: str, width: int, example: str) -> list:
    """The items of a list argument (obstacles, terminals), refusing a non-list and a lone entry given bare."""
    if isinstance(value, (str, bytes, Mapping)) or not isinstance(value, Iterable):
        raise ValueError(f"{name} must be a list of {example}, got {value!r}")
    items = list(value)
    if len(items) == width and all(isinstance(v, (int, float, np.number)) for v in items):
        one = tuple(v.item() if isinstance(v, np.generic) else v for v in items)
        raise ValueError(f"{name} must be a list of {example}; for the single entry {one} write [{one}]")
    return items


def _parse_obstacles(obstacles: Iterable | None) -> frozenset[Cell]:
    """The obstacle cells (None: none); an obstacle listed twice is the same obstacle."""
    if obstacles is None:
        return frozenset()
    items = _entries(obstacles, "obstacles", 2, "(row, col) cells")
    return frozenset(_as_cell(cell, "obstacles") for cell in items)


def _parse_terminals(terminals: Mapping | Iterable | None) -> dict[Cell, float]:
    """Accept {(row, col): reward} or an iterable of (row, col, reward) triples (JSON-friendly).

    A cell listed twice with the same reward is one terminal; with two rewards it is refused.
    """
    if terminals is None:
        return dict(DEFAULT_TERMINALS)
    if isinstance(terminals, Mapping):
        pairs = list(terminals.items())
    else:
        pairs = []
        form = "(row, col, reward) triples or a mapping {(row, col): reward}"
        for entry in _entries(terminals, "terminals", 3, form):
            parts = tuple(entry) if not isinstance(entry, (str, bytes)) and isinstance(entry, Iterable) else ()
            if len(parts) != 3:
                raise ValueError(f"terminals: {entry!r} is not a (row, col, reward) triple")
            pairs.append((parts[:2], parts[2]))
    parsed: dict[Cell, float] = {}
    for cell_value, reward_value in pairs:
        cell = _as_cell(cell_value, "terminals")
        reward = check_reward(reward_value, f"terminals: the reward of terminal {cell}")
        if parsed.get(cell, reward) != reward:
            raise ValueError(
                f"terminals: terminal {cell} is listed twice, with rewards {parsed[cell]!r} and {reward!r}; "
                "give each terminal cell one reward"
            )
        parsed[cell] = reward
    return parsed


def _check_rows_cols(rows: Any, cols: Any) -> tuple[int, int]:
    """Positive integers, and a grid whose tables fit in memory."""
    for name, value in (("rows", rows), ("cols", cols)):
        if not is_integer(value) or value < 1:
            raise ValueError(f"{name} must be a positive integer, got {value!r}")
    rows, cols = int(rows), int(cols)
    check_fits(
        f"rows={rows}, cols={cols}: the tables of the {rows}x{cols} grid ({rows * cols:,} states)",
        rows * cols * TABLE_BYTES_PER_STATE,
        TABLE_BYTES_PER_STATE,
        "states (rows * cols) on this machine",
    )
    return rows, cols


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
        self.rows, self.cols = _check_rows_cols(rows, cols)
        self.obstacles = _parse_obstacles(obstacles)
        self.terminals = _parse_terminals(terminals)
        self.step_reward = check_reward(step_reward, "step_reward")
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
        for cell in self.terminals:
            if not self._inside(cell):
                raise ValueError(f"terminal {cell} is outside {size}")
            if cell in self.obstacles:
                raise ValueError(f"cell {cell} cannot be both an obstacle and a terminal")
        if not self._inside(self.start):
            raise ValueError(f"start {self.start} is outside {size}")
        if self.start in self.obstacles:
            raise ValueError(f"start {self.start} is on an obstacle")
        if self.start in self.terminals:
            raise ValueError(f"start {self.start} is on a terminal cell")

    @staticmethod
    def _check_transition(transition: Any) -> np.ndarray:
        """A 4x4 float matrix whose rows are distributions; entries must be numbers (not bools or strings)."""
        shape_of = "(4, 4) (commanded action x executed move)"
        try:
            entries = np.asarray(transition, dtype=object)
        except (TypeError, ValueError):
            raise ValueError(f"transition must be a 4x4 matrix of probabilities, shape {shape_of}") from None
        if isinstance(transition, (str, bytes)) or entries.shape != (4, 4):
            got = f"{transition!r}" if entries.ndim == 0 else f"shape {entries.shape}"
            raise ValueError(f"transition must be a matrix of probabilities of shape {shape_of}, got {got}")
        for value in entries.flat:
            check_number(value, "transition: every entry (a probability)")
        matrix = entries.astype(np.float64)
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
        """The numpy tables of the world, in a few array operations over all states (cheap for large grids)."""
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

        self.move = self._moves(kind.reshape(rows, cols)).reshape(n, 4)
        self.alias_keep, self.alias_to = _alias_tables(self.transition)
        self._check_a_terminal_is_reachable()

    def _check_a_terminal_is_reachable(self) -> None:
        """A world whose start cannot reach a terminal is broken: every episode would run to the time limit."""
        ending = "every episode would run to the time limit"
        if not self.terminals:
            raise ValueError(f"the world has no terminal cell, so {ending}; give terminals=[(row, col, reward), ...]")
        directions = np.flatnonzero(self.transition.sum(axis=0) > 0)  # the moves that can happen
        if directions.size == 4:  # the cells joined to the start through non-obstacles (the first terminal ends it)
            from scipy import ndimage

            labels, _ = ndimage.label((self.kind != OBSTACLE).reshape(self.rows, self.cols))
            labels = labels.reshape(-1)
            if self.is_terminal[labels == labels[self.start_state]].any():
                return
            frontier = np.array([], dtype=np.int64)
        else:  # some moves never happen: reachability is directed, so walk it
            frontier = np.array([self.start_state])
        seen = np.zeros(self.n_states, dtype=bool)
        seen[self.start_state] = True
        while frontier.size:
            if self.is_terminal[frontier].any():
                return
            reached = self.move[frontier][:, directions].reshape(-1)
            frontier = np.unique(reached[~seen[reached]])
            seen[frontier] = True
        raise ValueError(
            f"no terminal can be reached from the start {self.start} (obstacles or the grid's edge wall it in), so "
            f"{ending}"
        )

    @staticmethod
    def _moves(kind: np.ndarray) -> np.ndarray:
        """(rows, cols, 4) next state of each cell and executed move, by shifting the grid one cell each way.

        A free cell moves into its neighbour unless that is outside or an obstacle; other cells stay put.
        """
        rows, cols = kind.shape
        states = np.arange(rows * cols).reshape(rows, cols)
        free, blocked = kind == FREE, kind == OBSTACLE
        move = np.repeat(states[:, :, None], 4, axis=2)
        for d, here, there in (
            (0, np.s_[1:, :], np.s_[:-1, :]),  # UP
            (1, np.s_[:, :-1], np.s_[:, 1:]),  # RIGHT
            (2, np.s_[:-1, :], np.s_[1:, :]),  # DOWN
            (3, np.s_[:, 1:], np.s_[:, :-1]),  # LEFT
        ):
            move[here + (d,)] = np.where(free[here] & ~blocked[there], states[there], states[here])
        return move

    def cell(self, state: int) -> Cell:
        """(row, col) of a state index."""
        return divmod(int(state), self.cols)

    def state(self, cell: Cell) -> int:
        """State index of a (row, col) cell."""
        return cell[0] * self.cols + cell[1]

    def check_start_state(self, state: Any) -> int:
        """A valid start index (free, non-terminal cell) or a ValueError saying which are allowed."""
        if is_integer(state) and 0 <= state < self.n_states and self.kind[state] == FREE:
            return int(state)
        free = self.start_states
        allowed = free.tolist() if free.size <= 50 else f"{free.size:,} cells, {free[:10].tolist()} and more"
        raise ValueError(f"start state {state!r} is not a free, non-terminal cell index; allowed: {allowed}")

    def model_bytes(self) -> int:
        """About how many bytes `transition_model()` takes (Python objects: hundreds of bytes per outcome)."""
        outcomes_per_free_state = int(np.count_nonzero(self.transition))
        n_free = int(self.start_states.size)
        outcomes = n_free * outcomes_per_free_state + (self.n_states - n_free) * 4
        return self.n_states * MODEL_BYTES_PER_STATE + outcomes * MODEL_BYTES_PER_OUTCOME

    def transition_model(self) -> dict[int, dict[int, list[tuple[float, int, float, bool]]]]:
        """The model in Gymnasium toy-text form: P[s][a] = [(prob, next_state, reward, terminated), ...].

        Terminal and obstacle cells are absorbing with reward 0, as in FrozenLake. The outcomes of each action
        are read from the tables for all states at once; only the lists and tuples are made one by one.
        """
        n = self.n_states
        per_action = []
        for a in range(4):
            columns = []
            for d in np.flatnonzero(self.transition[a] > 0.0):
                nxt = self.move[:, d]
                prob = repeat(float(self.transition[a, d]), n)
                rewards, ends = self.reward_of[nxt].tolist(), self.is_terminal[nxt].tolist()
                columns.append(zip(prob, nxt.tolist(), rewards, ends, strict=True))
            per_action.append([list(outcomes) for outcomes in zip(*columns, strict=True)])
        free = (self.kind == FREE).tolist()
        return {
            s: {0: up, 1: right, 2: down, 3: left} if is_free else {a: [(1.0, s, 0.0, True)] for a in range(4)}
            for s, (is_free, up, right, down, left) in enumerate(zip(free, *per_action, strict=True))
        }

    def model_arrays(self) -> ModelArrays:
        """The model of `transition_model()` as numpy arrays (`ModelArrays`), built for all states at once.

        A free cell's action ``a`` has one outcome per executed move ``d`` (K = 4): the cell ``move[s, d]`` with
        the probability ``transition[a, d]`` when that cell is no terminal, else probability 0 (entering a
        terminal ends the episode); moves that land in the same cell (against a wall) are merged into the first
        of them, in order, as the toy-text lists of `P` add up. The expected reward is the sum over the moves, in
        order, of ``transition[a, d]`` times the reward of the cell entered. Terminal and obstacle cells end at
        once with reward 0. So a solver reads from the arrays, bit for bit, the model it reads from `P`.
        The arrays are a small fraction of the Python objects of `P`; a grid whose arrays (and the sparse matrix
        a solver makes of them) would not fit in memory is refused with the bytes they need.
        """
        S, A = self.n_states, 4
        check_fits(
            f"the array model (model_arrays) of the {self.rows}x{self.cols} grid ({S:,} states)",
            S * ARRAY_MODEL_BYTES_PER_STATE,
            ARRAY_MODEL_BYTES_PER_STATE,
            "states (rows * cols) for an array model",
        )
        free = self.kind == FREE
        move = self.move.astype(np.int64)  # (S, 4): next state per executed move
        continues = ~self.is_terminal
        rewards = np.zeros((S, A))
        probs = np.zeros((S, A, 4))
        for a in range(A):
            for d in np.flatnonzero(self.transition[a] > 0.0):
                p = float(self.transition[a, d])
                rewards[:, a] += p * self.reward_of[move[:, d]]
                probs[:, a, d] = np.where(free & continues[move[:, d]], p, 0.0)
        rewards[~free] = 0.0
        next_states = np.broadcast_to(move[:, None, :], (S, A, 4))
        for later in range(1, 4):  # merge a move into the first earlier move that lands in the same cell
            merged = np.zeros((S, A), dtype=bool)
            for e in range(later):
                hit = ~merged & (next_states[..., e] == next_states[..., later])
                probs[..., e] = np.where(hit, probs[..., e] + probs[..., later], probs[..., e])
                merged |= hit
            probs[..., later] = np.where(merged, 0.0, probs[..., later])
        return ModelArrays(next_states, probs, rewards)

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
