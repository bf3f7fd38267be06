"""Warnings that point at the user's line: the first caller outside sb3_mc and SB3, however deep the call is."""

from __future__ import annotations

import importlib.util
import os
import sys
import warnings
from types import FrameType


def _folder(path: str) -> str:
    return os.path.dirname(os.path.abspath(path)) + os.sep


# SB3's folder is found without importing SB3 (and torch), which the command line may not need; SB3 is a
# dependency, so its spec is there.
_SB3_INIT = getattr(importlib.util.find_spec("stable_baselines3"), "origin", None) or ""
_LIBRARIES = tuple(_folder(path) for path in (_SB3_INIT, os.path.dirname(os.path.abspath(__file__))) if path)


def warn(message: str, category: type[Warning] = UserWarning) -> None:
    """`warnings.warn` at the nearest frame outside sb3_mc and SB3 (whose `predict`, `learn` call ours)."""
    frame: FrameType | None = sys._getframe(1)
    level = 2
    while frame is not None and os.path.abspath(frame.f_code.co_filename).startswith(_LIBRARIES):
        frame, level = frame.f_back, level + 1
    warnings.warn(message, category, stacklevel=level)
