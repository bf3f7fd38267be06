"""`--refresh-returns None 1000`: the MonteCarloControl refresh_returns values a bench runs in turn."""

from __future__ import annotations

import argparse


def refresh_value(text: str) -> int | None:
    """One value of --refresh-returns: "None" (off) or a number of returns."""
    return None if text == "None" else int(float(text))


def add_refresh_argument(parser: argparse.ArgumentParser, default: list[int | None] | None = None) -> None:
    """--refresh-returns: the refresh_returns values to run, each in turn (default: None only)."""
    parser.add_argument(
        "--refresh-returns",
        nargs="+",
        type=refresh_value,
        default=[None] if default is None else default,
        help='refresh_returns values to run in turn: "None" (off) or N',
    )
