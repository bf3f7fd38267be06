"""Text pictures of grid-world policies and values, in the classic `> > > *` layout."""

from __future__ import annotations

from typing import Any

import numpy as np

from envs.layout import ARROWS, OBSTACLE, TERMINAL, GridLayout
from sb3_mc.blackjack_model import N_STATES as BLACKJACK_STATES
from sb3_mc.blackjack_model import state_index
from sb3_mc.common.tabular_spaces import StateIndexer
from sb3_mc.common.vec_attrs import first_env_attr


def grid_layout(env: Any) -> GridLayout | None:
    """The `GridLayout` behind an env, a wrapped env, a VecEnv of grid worlds, or None for other envs."""
    if isinstance(env, GridLayout):
        return env
    for candidate in (env, getattr(env, "unwrapped", None)):
        layout = getattr(candidate, "layout", None)
        if isinstance(layout, GridLayout):
            return layout
    layout = first_env_attr(env, "layout")
    return layout if isinstance(layout, GridLayout) else None


class NotAGridError(TypeError, ValueError):
    """A layout argument that is no grid world: a TypeError, and a ValueError as `sb3_mc.plots` raises for it."""


def as_layout(layout: Any) -> GridLayout:
    """The `GridLayout` of a layout, a grid-world env (also wrapped) or a VecEnv of grid worlds; `NotAGridError`
    (a TypeError) for anything else, naming what is allowed."""
    found = grid_layout(layout)
    if found is None:
        raise NotAGridError(
            "expected a GridLayout, a grid-world env (GridWorldEnv, also wrapped) or a VecEnv of grid worlds "
            f"(GridWorldVecEnv, a DummyVecEnv of them), got {type(layout).__name__}"
        )
    return found


def _cells(layout: GridLayout, fill: Any) -> list[list[str]]:
    rows = []
    for r in range(layout.rows):
        row = []
        for c in range(layout.cols):
            s = r * layout.cols + c
            if layout.kind[s] == OBSTACLE:
                row.append("#")
            elif layout.kind[s] == TERMINAL:
                row.append("*")
            else:
                row.append(fill(s))
        rows.append(row)
    return rows


def policy_picture(layout: Any, policy: np.ndarray, unknown: np.ndarray | None = None) -> str:
    """Arrows of a deterministic policy: `^ > v <`, `#` obstacle, `*` terminal, `?` where `unknown` is set.

    `layout` may also be a grid-world env or a VecEnv of them (see `as_layout`)."""
    layout = as_layout(layout)
    policy = np.asarray(policy)

    def arrow(s: int) -> str:
        if unknown is not None and unknown[s]:
            return "?"
        return ARROWS[int(policy[s])]

    return "\n".join(" ".join(row) for row in _cells(layout, arrow))


def utilities(layout: Any, values: np.ndarray, gamma: float) -> np.ndarray:
    """Russell & Norvig's utilities `U(s) = R(s) + gamma * V(s)`; a terminal's utility is its reward.

    `layout` may also be a grid-world env or a VecEnv of them (see `as_layout`)."""
    layout = as_layout(layout)
    values = np.asarray(values, dtype=np.float64)
    u = layout.reward_of + gamma * values
    u[layout.kind == TERMINAL] = layout.reward_of[layout.kind == TERMINAL]
    return u


def value_picture(layout: Any, values: np.ndarray, digits: int = 4, terminal_rewards: bool = True) -> str:
    """A grid of numbers: `#` obstacle, terminals as their reward (`+1`, `-1`), `.` for NaN (no estimate).

    `layout` may also be a grid-world env or a VecEnv of them (see `as_layout`)."""
    layout = as_layout(layout)
    values = np.asarray(values, dtype=np.float64)
    width = digits + 3

    def number(s: int) -> str:
        return " " * (width - 1) + "." if np.isnan(values[s]) else f"{values[s]:{width}.{digits}f}"

    rows = _cells(layout, number)
    for r, row in enumerate(rows):
        for c, text in enumerate(row):
            s = r * layout.cols + c
            if text == "#":
                row[c] = f"{'#':>{width}}"
            elif text == "*":
                label = f"{layout.reward_of[s]:+g}" if terminal_rewards else "*"
                row[c] = f"{label:>{width}}"
    return "\n".join(" ".join(row) for row in rows)


def side_by_side(left: str, right: str, gap: int = 6, titles: tuple[str, str] | None = None) -> str:
    """Two multi-line blocks next to each other (for learned vs optimal)."""
    a, b = left.splitlines(), right.splitlines()
    if titles:
        a, b = [titles[0], *a], [titles[1], *b]
    width = max((len(line) for line in a), default=0)
    height = max(len(a), len(b))
    a += [""] * (height - len(a))
    b += [""] * (height - len(b))
    return "\n".join(f"{x:<{width}}{' ' * gap}{y}".rstrip() for x, y in zip(a, b, strict=True))


# --------------------------------------------------------------------------- non-grid tabular envs
def _format_state(observation: Any) -> str:
    if isinstance(observation, np.ndarray):
        return "[" + ", ".join(str(int(v)) for v in observation) + "]"
    return str(observation)


def state_table(
    indexer: StateIndexer,
    values: np.ndarray,
    policy: np.ndarray | None = None,
    action_names: list[str] | None = None,
    counts: np.ndarray | None = None,
    only_visited: bool = True,
    max_rows: int | None = None,
    digits: int = 4,
    states: np.ndarray | None = None,
    unknown: np.ndarray | None = None,
) -> str:
    """A plain-text table of state (as its observation), greedy action, value (`-`: no estimate) and visits.

    `counts` may be per state (S,) or per state-action pair (S, A), summed over the actions. With
    `only_visited`, only states with visits are listed (without `counts`: states whose value is not NaN);
    `states` (indices) lists those instead, visited or not. Where the (S,) mask `unknown` is set the action
    is `?`: training never visited the state, so its action is a guess. `max_rows` cuts the table after that
    many states, with a line saying how many were left out.
    """
    n = indexer.n_states
    values = np.asarray(values, dtype=np.float64)
    if values.shape != (n,):
        raise ValueError(f"values must have shape ({n},) for this observation space, got {values.shape}")
    if policy is not None:
        policy = np.asarray(policy)
        if policy.shape != (n,):
            raise ValueError(f"policy must have shape ({n},) for this observation space, got {policy.shape}")
        if action_names is not None and policy.size and not (0 <= policy.min() and policy.max() < len(action_names)):
            raise ValueError(f"policy has actions outside 0..{len(action_names) - 1} ({len(action_names)} names)")
    if counts is not None:
        counts = np.asarray(counts)
        if counts.ndim == 2 and counts.shape[0] == n:
            counts = counts.sum(axis=1)
        if counts.shape != (n,):
            raise ValueError(f"counts must have shape ({n},) or ({n}, n_actions), got {counts.shape}")
    if max_rows is not None and (isinstance(max_rows, bool) or not isinstance(max_rows, int) or max_rows < 1):
        raise ValueError(f"max_rows must be a positive integer or None, got {max_rows!r}")
    if unknown is not None:
        unknown = np.asarray(unknown, dtype=bool)
        if unknown.shape != (n,):
            raise ValueError(f"unknown must have shape ({n},) for this observation space, got {unknown.shape}")

    if states is not None:
        states = np.asarray(states, dtype=np.int64).reshape(-1)
        if states.size and not (0 <= states.min() and states.max() < n):
            raise ValueError(f"states must be indices in 0..{n - 1}")
    elif not only_visited:
        states = np.arange(n)
    elif counts is not None:
        states = np.flatnonzero(counts > 0)
    else:
        states = np.flatnonzero(~np.isnan(values))
    hidden = 0
    if max_rows is not None and states.size > max_rows:
        hidden = states.size - max_rows
        states = states[:max_rows]

    observations = [_format_state(indexer.observation(s)) for s in states]
    columns: list[tuple[str, list[str], str]] = [("state", observations, "<")]
    guessed = policy is not None and unknown is not None and bool(unknown[states].any())
    if policy is not None:
        names = [str(action_names[int(policy[s])]) if action_names else str(int(policy[s])) for s in states]
        if unknown is not None:
            names = ["?" if unknown[s] else name for s, name in zip(states, names, strict=True)]
        columns.append(("action", names, "<"))
    shown = ["-" if np.isnan(values[s]) else f"{values[s]:.{digits}f}" for s in states]
    columns.append(("value", shown, ">"))
    if counts is not None:
        columns.append(("visits", [str(int(counts[s])) for s in states], ">"))

    widths = [max([len(header), *(len(cell) for cell in cells)]) for header, cells, _ in columns]
    lines = [
        "  ".join(f"{header:{align}{w}}" for (header, _, align), w in zip(columns, widths, strict=True)).rstrip(),
        "  ".join("-" * w for w in widths),
    ]
    for i in range(states.size):
        cells = (f"{cells[i]:{align}{w}}" for (_, cells, align), w in zip(columns, widths, strict=True))
        lines.append("  ".join(cells).rstrip())
    if states.size == 0:
        lines.append("(no visited states)" if only_visited else "(no states)")
    if hidden:
        lines.append(f"... {hidden} more states not shown")
    if "-" in shown:
        lines.append("(- : no estimate, the state was never visited)")
    if guessed:
        lines.append("(? : never visited in training, so the action is a guess)")
    return "\n".join(lines)


#: Blackjack-v1: Tuple(Discrete(32), Discrete(11), Discrete(2)); its states are numbered by
#: `sb3_mc.blackjack_model.state_index` (BLACKJACK_STATES of them).
BLACKJACK_SHAPE = (32, 11, 2)
BLACKJACK_SUMS = tuple(range(21, 11, -1))
BLACKJACK_DEALER = tuple(range(1, 11))

#: The state index of a Blackjack-v1 observation `(player_sum, dealer, usable_ace)`: the model's own numbering.
blackjack_index = state_index


def blackjack_cells(usable_ace: int) -> np.ndarray:
    """The state indices (10, 10) of Sutton & Barto's Blackjack grids: row i is player sum 12 + i, column j is
    dealer card j + 1 (`usable_ace` 1 or 0 chooses the grid)."""
    return np.array(
        [[state_index(total, dealer, usable_ace) for dealer in BLACKJACK_DEALER] for total in range(12, 22)],
        dtype=np.int64,
    )


def blackjack_policy_text(policy: np.ndarray, unknown: np.ndarray | None = None) -> str:
    """A Blackjack policy as Sutton & Barto's Figure 5.2: `S` stick (0), `H` hit (1), for player sums 21..12.

    Two blocks, "usable ace" and "no usable ace"; columns are the dealer's showing card A, 2 .. 10. A hand
    where the mask `unknown` is set (never visited in training: its action is a guess) shows `?`.
    """
    policy = np.asarray(policy)
    if policy.shape != (BLACKJACK_STATES,):
        raise ValueError(
            f"a Blackjack-v1 policy must have shape ({BLACKJACK_STATES},) (32 sums x 11 dealer cards x 2), "
            f"got {policy.shape}"
        )
    if unknown is not None and np.shape(unknown) != (BLACKJACK_STATES,):
        raise ValueError(f"unknown must have shape ({BLACKJACK_STATES},), got {np.shape(unknown)}")
    marks = np.zeros(BLACKJACK_STATES, dtype=bool) if unknown is None else np.asarray(unknown, dtype=bool)
    header = "sum" + "".join(f"{'A' if d == 1 else d:>3}" for d in BLACKJACK_DEALER)
    blocks = []
    guessed = False
    for ace, name in ((1, "usable ace"), (0, "no usable ace")):
        lines = [name, header]
        for total in BLACKJACK_SUMS:
            row = f"{total:>3}"
            for dealer in BLACKJACK_DEALER:
                state = state_index(total, dealer, ace)
                action = policy[state]
                if action not in (0, 1):
                    raise ValueError(
                        f"Blackjack actions are 0 (stick) and 1 (hit); the policy has {action!r} at "
                        f"(player sum {total}, dealer {dealer}, usable ace {ace})"
                    )
                guessed = guessed or bool(marks[state])
                row += f"{'?' if marks[state] else 'S' if action == 0 else 'H':>3}"
            lines.append(row)
        blocks.append("\n".join(lines))
    if guessed:
        blocks.append("(? : never visited in training, so the action is a guess)")
    return "\n\n".join(blocks)
