"""Text pictures of grid-world policies and values, in the classic `> > > *` layout."""

from __future__ import annotations

from typing import Any

import numpy as np

from envs.layout import ARROWS, OBSTACLE, TERMINAL, GridLayout


def grid_layout(env: Any) -> GridLayout | None:
    """The `GridLayout` behind an env, a wrapped env, a VecEnv of grid worlds, or None for other envs."""
    if isinstance(env, GridLayout):
        return env
    for candidate in (env, getattr(env, "unwrapped", None)):
        layout = getattr(candidate, "layout", None)
        if isinstance(layout, GridLayout):
            return layout
    get_attr = getattr(env, "get_attr", None)
    if callable(get_attr):
        try:
            layout = get_attr("layout", indices=[0])[0]
        except (AttributeError, IndexError):
            return None
        if isinstance(layout, GridLayout):
            return layout
    return None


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


def policy_picture(layout: GridLayout, policy: np.ndarray, unknown: np.ndarray | None = None) -> str:
    """Arrows of a deterministic policy: `^ > v <`, `#` obstacle, `*` terminal, `?` where `unknown` is set."""
    policy = np.asarray(policy)

    def arrow(s: int) -> str:
        if unknown is not None and unknown[s]:
            return "?"
        return ARROWS[int(policy[s])]

    return "\n".join(" ".join(row) for row in _cells(layout, arrow))


def utilities(layout: GridLayout, values: np.ndarray, gamma: float) -> np.ndarray:
    """Russell & Norvig's utilities `U(s) = R(s) + gamma * V(s)`; a terminal's utility is its reward."""
    values = np.asarray(values, dtype=np.float64)
    u = layout.reward_of + gamma * values
    u[layout.kind == TERMINAL] = layout.reward_of[layout.kind == TERMINAL]
    return u


def value_picture(layout: GridLayout, values: np.ndarray, digits: int = 4, terminal_rewards: bool = True) -> str:
    """A grid of numbers: `#` obstacle, terminals as their reward (`+1`, `-1`), `.` for NaN (no estimate)."""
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
