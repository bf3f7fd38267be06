"""Blackjack's 200 cells of Sutton & Barto's figures (player sum 12-21 x dealer card 1-10, per usable ace), and
their surfaces and heatmaps."""

from __future__ import annotations

from typing import Any

import numpy as np

from sb3_mc.text import blackjack_cells

SUMS = np.arange(12, 22)
CARDS = np.arange(1, 11)
ACES = (1, 0)  # the book's order: usable ace first
ACE_TITLES = {1: "usable ace", 0: "no usable ace"}


def cell_indices(usable_ace: int) -> np.ndarray:
    """State indices (10, 10) of the cells: row i is player sum 12 + i, column j is dealer card j + 1."""
    return blackjack_cells(usable_ace)


def figure_cells() -> np.ndarray:
    """The 200 state indices of both grids."""
    return np.concatenate([cell_indices(ace).ravel() for ace in ACES])


def draw_surface(ax: Any, values: np.ndarray, usable_ace: int, title: str) -> None:
    """V (704,) of one grid as a 3-D surface on `ax` (a 3d axes), as the book draws it; NaN cells left out."""
    grid = np.asarray(values, dtype=np.float64)[cell_indices(usable_ace)]
    cards, sums = np.meshgrid(CARDS, SUMS)
    ax.plot_surface(
        cards,
        sums,
        np.ma.masked_invalid(grid),
        cmap="viridis",
        vmin=-1,
        vmax=1,
        linewidth=0.2,
        edgecolor="0.3",
        antialiased=True,
    )
    ax.set_zlim(-1, 1)
    ax.set_xticks([1, 4, 7, 10], ["A", "4", "7", "10"])
    ax.set_yticks([12, 15, 18, 21])
    ax.set_zticks([-1, 0, 1])
    ax.set_xlabel("dealer showing", fontsize=8)
    ax.set_ylabel("player sum", fontsize=8)
    ax.set_title(title, fontsize=9)
    ax.view_init(elev=30, azim=-125)
