"""PNG pictures of tabular results: grid-world heatmaps, learning curves, Blackjack policies, value plots.

The learning curves are drawn by `sb3_mc.learning_curves` and the plumbing is `sb3_mc.png`; both are reached
from here.

Needs matplotlib (`pip install 'sb3-mc[plots]'`), imported only when a function is called. Figures are drawn
with matplotlib's object-oriented API on an Agg canvas, so no window opens, no pyplot state is touched and the
backend of an interactive session is left alone. Every function writes a PNG and returns its path.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from envs.layout import MOVES, OBSTACLE, TERMINAL, GridLayout
from sb3_mc.learning_curves import save_learning_curves
from sb3_mc.png import PathLike
from sb3_mc.png import figure as _figure
from sb3_mc.png import mpl as _mpl
from sb3_mc.png import save as _save
from sb3_mc.png import text_color as _text_color
from sb3_mc.text import BLACKJACK_STATES, as_layout, blackjack_cells

__all__ = [
    "save_blackjack_policy",
    "save_grid_comparison",
    "save_grid_heatmap",
    "save_learning_curves",
    "save_value_table_plot",
]

_VALUE_CMAP = "RdYlGn"
_OBSTACLE_RGBA = (0.42, 0.42, 0.42, 1.0)
_NO_ESTIMATE_RGBA = (1.0, 1.0, 1.0, 1.0)
_STICK_COLOR = "#4c72b0"
_HIT_COLOR = "#f2b134"
_DIFF_COLOR = "#1f4fff"
# Cells smaller than this (grids more than 45 cells across) get no value text, and their arrows are drawn at once.
_DETAIL_INCHES = 0.2
_TERMINAL_RGBA = (0.95, 0.95, 0.95, 1.0)
_WIN_COLOR = "#1b7837"
_LOSS_COLOR = "#b2182b"


# ---------------------------------------------------------------------------------------- grid worlds
def _grid_array(layout: GridLayout, array: Any, what: str, dtype: Any = np.float64) -> np.ndarray:
    """A per-state array of shape (n_states,), also accepted as (rows, cols)."""
    arr = np.asarray(array, dtype=dtype)
    n = layout.n_states
    if arr.shape == (layout.rows, layout.cols):
        arr = arr.reshape(n)
    if arr.shape != (n,):
        raise ValueError(
            f"{what} must have shape ({n},) or ({layout.rows}, {layout.cols}) for the "
            f"{layout.rows}x{layout.cols} grid, got {arr.shape}"
        )
    return arr


def _grid_policy(layout: GridLayout, policy: Any, what: str) -> np.ndarray | None:
    if policy is None:
        return None
    raw = _grid_array(layout, policy, what, dtype=np.float64)
    if not np.all(np.isfinite(raw)) or not np.all(raw == np.round(raw)) or raw.min() < 0 or raw.max() > 3:
        raise ValueError(f"{what} must hold actions 0 (UP), 1 (RIGHT), 2 (DOWN) or 3 (LEFT)")
    return raw.astype(np.int64)


def _grid_norm(layout: GridLayout, *value_arrays: np.ndarray) -> Any:
    """A colour scale over the finite values of the free cells (terminals and obstacles are drawn apart)."""
    mpl = _mpl()
    free = layout.kind == 0
    finite = np.concatenate([v[free][np.isfinite(v[free])] for v in value_arrays])
    if finite.size == 0:
        low, high = 0.0, 1.0
    else:
        low, high = float(finite.min()), float(finite.max())
        if high - low < 1e-12:
            low, high = low - 0.5, high + 0.5
    return mpl.colors.Normalize(vmin=low, vmax=high)


def _draw_grid(
    ax: Any,
    layout: GridLayout,
    values: np.ndarray,
    policy: np.ndarray | None,
    unknown: np.ndarray | None,
    norm: Any,
    title: str | None,
    mistakes: np.ndarray | None = None,
) -> int:
    """Draw one grid heatmap on `ax`; arrows of the states where `mistakes` is set are blue. Returns their count."""
    mpl = _mpl()
    cmap = mpl.colormaps[_VALUE_CMAP]
    rows, cols = layout.rows, layout.cols
    font = float(np.clip(_cell_inches(layout) * 9.0, 4.0, 12.0))
    image = np.ones((rows, cols, 4))
    differ = 0
    any_nan = False
    for s in range(layout.n_states):
        r, c = layout.cell(s)
        kind = layout.kind[s]
        if kind == OBSTACLE:
            image[r, c] = _OBSTACLE_RGBA
        elif kind == TERMINAL:
            image[r, c] = _TERMINAL_RGBA
        elif np.isnan(values[s]):
            image[r, c] = _NO_ESTIMATE_RGBA
        else:
            image[r, c] = cmap(norm(values[s]))
    ax.imshow(image, interpolation="nearest")

    detailed = _cell_inches(layout) >= _DETAIL_INCHES
    arrows: list[tuple[float, float, float, float, str]] = []  # x, y, dx, dy, colour (compact drawing)
    for s in range(layout.n_states):
        r, c = layout.cell(s)
        kind = layout.kind[s]
        ink = _text_color(tuple(image[r, c]))
        if kind == OBSTACLE:
            continue
        if kind == TERMINAL:
            reward = layout.reward_of[s]
            color = _WIN_COLOR if reward > 0 else _LOSS_COLOR if reward < 0 else "0.3"
            ax.add_patch(mpl.patches.Rectangle((c - 0.42, r - 0.42), 0.84, 0.84, fill=False, edgecolor=color, lw=2.5))
            ax.text(c, r, f"{reward:+g}", ha="center", va="center", fontsize=font * 1.3, weight="bold", color=color)
            continue
        if np.isnan(values[s]):
            any_nan = True
            if detailed:
                ax.add_patch(
                    mpl.patches.Rectangle(
                        (c - 0.5, r - 0.5), 1, 1, fill=False, hatch="///", edgecolor="0.7", linewidth=0
                    )
                )
                ax.text(c, r, "no\nestimate", ha="center", va="center", fontsize=font * 0.7, color="0.35")
            continue
        has_arrow = policy is not None and not (unknown is not None and unknown[s])
        wrong = has_arrow and mistakes is not None and bool(mistakes[s])
        differ += int(wrong)
        if not detailed:
            if has_arrow:
                assert policy is not None  # has_arrow says so
                dr, dc = MOVES[int(policy[s])]
                arrows.append((c - 0.3 * dc, r - 0.3 * dr, 0.6 * dc, 0.6 * dr, _DIFF_COLOR if wrong else ink))
            continue
        ax.text(
            c, r - (0.22 if has_arrow else 0.0), f"{values[s]:.3f}", ha="center", va="center", fontsize=font, color=ink
        )
        if has_arrow:
            assert policy is not None  # has_arrow says so
            dr, dc = MOVES[int(policy[s])]
            half = 0.2
            ax.annotate(
                "",
                xy=(c + dc * half, r + 0.18 + dr * half),
                xytext=(c - dc * half, r + 0.18 - dr * half),
                arrowprops={
                    "arrowstyle": "-|>",
                    "color": _DIFF_COLOR if wrong else ink,
                    "lw": 1.6 if wrong else 1.2,
                    "mutation_scale": font * 1.3,
                    "shrinkA": 0,
                    "shrinkB": 0,
                },
            )
    if arrows:
        x, y, dx, dy, colors = zip(*arrows, strict=True)
        ax.quiver(x, y, dx, dy, color=list(colors), angles="xy", scale_units="xy", scale=1, width=0.0015)

    ax.set_xticks(np.arange(0, cols, max(1, cols // 20)))
    ax.set_yticks(np.arange(0, rows, max(1, rows // 20)))
    ax.set_xticks(np.arange(-0.5, cols), minor=True)
    ax.set_yticks(np.arange(-0.5, rows), minor=True)
    ax.grid(which="minor", color="black", linewidth=1.0 if detailed else 0.2)
    ax.tick_params(which="minor", length=0)
    ax.tick_params(labelsize=max(font * 0.7, 5))
    ax.set_xlim(-0.5, cols - 0.5)
    ax.set_ylim(rows - 0.5, -0.5)
    if title:
        ax.set_title(title, fontsize=max(font, 9))
    notes = []
    if any_nan:
        notes.append("hatched: no estimate" if detailed else "white: no estimate")  # compact cells are not hatched
    if mistakes is not None and policy is not None and differ:
        notes.append(f"blue arrows: not an optimal action ({differ})")
    if notes:
        ax.set_xlabel("; ".join(notes), fontsize=max(font * 0.75, 6))
    return differ


def _cell_inches(layout: GridLayout) -> float:
    return min(1.4, 9.0 / max(layout.rows, layout.cols))


def _grid_size(layout: GridLayout) -> tuple[float, float]:
    cell = _cell_inches(layout)
    return layout.cols * cell, layout.rows * cell


def save_grid_heatmap(
    layout: GridLayout | Any,
    values: np.ndarray,
    policy: np.ndarray | None = None,
    path: PathLike | None = None,
    title: str | None = None,
    unknown: np.ndarray | None = None,
) -> Path:
    """Heatmap of V on the grid, the value in each cell and an arrow for the greedy action; returns the path.

    Obstacles are grey, terminals are labelled with their reward, cells whose value is NaN are hatched
    ("no estimate") and get no arrow, nor do cells where `unknown` is set. `layout` may be a grid-world env.
    `values` and `policy` are per state (n_states,) or (rows, cols).
    """
    layout = as_layout(layout)
    values = _grid_array(layout, values, "values")
    policy = _grid_policy(layout, policy, "policy")
    unknown = None if unknown is None else _grid_array(layout, unknown, "unknown", dtype=bool)
    width, height = _grid_size(layout)
    fig = _figure(width + 1.6, height + 1.0)
    ax = fig.add_subplot()
    norm = _grid_norm(layout, values)
    _draw_grid(ax, layout, values, policy, unknown, norm, title)
    fig.colorbar(_mpl().cm.ScalarMappable(norm=norm, cmap=_VALUE_CMAP), ax=ax, label="V(s)", shrink=0.9)
    return _save(fig, path)


def _mistakes(
    layout: GridLayout, policy: np.ndarray | None, optimal_policy: np.ndarray | None, optimal_q: np.ndarray | None
) -> np.ndarray | None:
    """Per state, whether `policy`'s action is not optimal: by `optimal_q` (ties count) or else `optimal_policy`."""
    if policy is None or (optimal_policy is None and optimal_q is None):
        return None
    if optimal_q is None:
        return policy != optimal_policy
    from sb3_mc.dp import optimal_actions

    q = np.asarray(optimal_q, dtype=np.float64)
    if q.shape != (layout.n_states, len(MOVES)):
        raise ValueError(f"optimal_q must have shape ({layout.n_states}, {len(MOVES)}) for this grid, got {q.shape}")
    return ~optimal_actions(q)[np.arange(layout.n_states), policy]


def save_grid_comparison(
    layout: GridLayout | Any,
    learned_values: np.ndarray,
    learned_policy: np.ndarray | None,
    optimal_values: np.ndarray,
    optimal_policy: np.ndarray | None,
    path: PathLike,
    title: str | None = None,
    optimal_q: np.ndarray | None = None,
    reference_title: str = "optimal (dynamic programming)",
) -> Path:
    """Learned (left) and optimal (right; or other values to compare with, named by `reference_title`) heatmaps
    on one colour scale; returns the path.

    Learned arrows that are not an optimal action are drawn in blue: with `optimal_q` (Q*, (n_states, 4), e.g.
    `value_iteration(...).Q`) every action of a tie counts as optimal, without it only `optimal_policy`'s.
    NaN learned values are hatched.
    """
    layout = as_layout(layout)
    learned_values = _grid_array(layout, learned_values, "learned_values")
    optimal_values = _grid_array(layout, optimal_values, "optimal_values")
    learned_policy = _grid_policy(layout, learned_policy, "learned_policy")
    optimal_policy = _grid_policy(layout, optimal_policy, "optimal_policy")
    mistakes = _mistakes(layout, learned_policy, optimal_policy, optimal_q)
    width, height = _grid_size(layout)
    fig = _figure(2 * width + 2.0, height + 1.3)
    left, right = fig.subplots(1, 2)
    norm = _grid_norm(layout, learned_values, optimal_values)
    differ = _draw_grid(left, layout, learned_values, learned_policy, None, norm, "learned", mistakes=mistakes)
    _draw_grid(right, layout, optimal_values, optimal_policy, None, norm, reference_title)
    fig.colorbar(_mpl().cm.ScalarMappable(norm=norm, cmap=_VALUE_CMAP), ax=[left, right], label="V(s)", shrink=0.9)
    if learned_policy is not None and optimal_policy is not None:
        drawn = int(np.isfinite(learned_values[layout.start_states]).sum())
        summary = f"{drawn - differ} of {drawn} estimated free cells take an optimal action"
        fig.suptitle(f"{title}\n{summary}" if title else summary)
    elif title:
        fig.suptitle(title)
    return _save(fig, path)


# ------------------------------------------------------------------------------------------ Blackjack
def _blackjack_grids(array: np.ndarray) -> dict[int, np.ndarray]:
    """(10, 10) grids per usable ace: row i is player sum 12 + i, column j is dealer card j + 1."""
    return {ace: array[blackjack_cells(ace)] for ace in (1, 0)}


def _blackjack_axes(ax: Any, title: str) -> None:
    ax.set_xticks(range(1, 11), ["A", *map(str, range(2, 11))])
    ax.set_yticks(range(12, 22))
    ax.set_xlabel("dealer showing")
    ax.set_ylabel("player sum")
    ax.set_title(title)


def save_blackjack_policy(
    policy: np.ndarray, path: PathLike, values: np.ndarray | None = None, title: str | None = None
) -> Path:
    """Sutton & Barto Figure 5.2 for Blackjack-v1 (704 states): stick/hit by player sum and dealer card.

    Panels "usable ace" and "no usable ace"; with `values` (704,) two more panels show V as heatmaps
    (NaN: no estimate, left white). Returns the path of the PNG.
    """
    mpl = _mpl()
    policy = np.asarray(policy)
    if policy.shape != (BLACKJACK_STATES,):
        raise ValueError(f"a Blackjack-v1 policy must have shape ({BLACKJACK_STATES},), got {policy.shape}")
    if values is not None:
        values = np.asarray(values, dtype=np.float64)
        if values.shape != (BLACKJACK_STATES,):
            raise ValueError(f"Blackjack-v1 values must have shape ({BLACKJACK_STATES},), got {values.shape}")
    actions = _blackjack_grids(policy)
    for grid in actions.values():
        if not np.isin(grid, (0, 1)).all():
            raise ValueError("Blackjack actions are 0 (stick) and 1 (hit); the policy holds other values")
    extent = (0.5, 10.5, 11.5, 21.5)
    n_rows = 1 if values is None else 2
    fig = _figure(9.0, 4.2 * n_rows + 0.5)
    axes = fig.subplots(n_rows, 2, squeeze=False)
    cmap = mpl.colors.ListedColormap([_STICK_COLOR, _HIT_COLOR])
    for ax, ace in zip(axes[0], (1, 0), strict=True):
        grid = actions[ace].astype(np.float64)
        ax.imshow(grid, origin="lower", extent=extent, cmap=cmap, vmin=0, vmax=1, interpolation="nearest")
        for i in range(10):
            for j in range(10):
                ax.text(j + 1, i + 12, "S" if grid[i, j] == 0 else "H", ha="center", va="center", fontsize=7)
        _blackjack_axes(ax, "usable ace" if ace else "no usable ace")
    handles = [
        mpl.patches.Patch(color=_STICK_COLOR, label="stick (0)"),
        mpl.patches.Patch(color=_HIT_COLOR, label="hit (1)"),
    ]
    axes[0, 1].legend(handles=handles, loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=9)
    if values is not None:
        grids = _blackjack_grids(values)
        finite = values[np.isfinite(values)]
        bound = float(np.max(np.abs(finite))) if finite.size else 1.0
        norm = mpl.colors.Normalize(vmin=-max(bound, 1e-9), vmax=max(bound, 1e-9))
        value_cmap = mpl.colormaps[_VALUE_CMAP].with_extremes(bad="white")
        for ax, ace in zip(axes[1], (1, 0), strict=True):
            grid = grids[ace]
            ax.imshow(np.ma.masked_invalid(grid), origin="lower", extent=extent, cmap=value_cmap, norm=norm)
            for i in range(10):
                for j in range(10):
                    v = grid[i, j]
                    label = "-" if np.isnan(v) else f"{v:.2f}"
                    color = "0.4" if np.isnan(v) else _text_color(value_cmap(norm(v)))
                    ax.text(j + 1, i + 12, label, ha="center", va="center", fontsize=5.5, color=color)
            _blackjack_axes(ax, f"V, {'usable ace' if ace else 'no usable ace'}")
        fig.colorbar(mpl.cm.ScalarMappable(norm=norm, cmap=value_cmap), ax=axes[1].tolist(), label="V(s)")
    fig.suptitle(title or "Blackjack policy")
    return _save(fig, path)


# ---------------------------------------------------------------------------------- other tabular envs
def save_value_table_plot(values: np.ndarray, path: PathLike, title: str | None = None) -> Path:
    """V per state index for any tabular env: bars (up to 64 states) or a line; NaN states are skipped."""
    values = np.asarray(values, dtype=np.float64)
    if values.ndim != 1 or values.size == 0:
        hint = " (for a Q table pass e.g. q.max(axis=1))" if values.ndim == 2 else ""
        raise ValueError(f"values must be a non-empty 1-D array (n_states,), got shape {values.shape}{hint}")
    n = values.size
    x = np.arange(n)
    finite = np.isfinite(values)
    fig = _figure(min(max(6.0, n * 0.12), 14.0), 3.8)
    ax = fig.add_subplot()
    if not finite.any():
        ax.text(0.5, 0.5, "no estimates", transform=ax.transAxes, ha="center", va="center", color="0.4")
    elif n <= 64:
        colors = np.where(values[finite] >= 0, "#4c9f70", "#c0504d")
        ax.bar(x[finite], values[finite], color=colors, width=0.8)
    else:
        ax.plot(x, np.where(finite, values, np.nan), marker=".", markersize=3, linewidth=0.8)
    ax.axhline(0.0, color="0.3", linewidth=0.8)
    ax.set_xlim(-0.5 - 0.01 * n, n - 0.5 + 0.01 * n)
    ax.set_xlabel("state index")
    ax.set_ylabel("V(s)")
    ax.grid(alpha=0.3, axis="y")
    missing = int(n - finite.sum())
    subtitle = f"{missing} of {n} states without an estimate (not drawn)" if missing else f"{n} states"
    ax.set_title(f"{title}\n{subtitle}" if title else subtitle, fontsize=10)
    return _save(fig, path)
