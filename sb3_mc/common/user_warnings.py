"""Warnings that point at the user's line: the first caller outside sb3_mc and SB3, however deep the call is."""

from __future__ import annotations

import os
import sys
import warnings
from types import FrameType

import stable_baselines3

_LIBRARIES = tuple(
    os.path.dirname(os.path.abspath(module_file)) + os.sep for module_file in (stable_baselines3.__file__,)
) + (os.path.dirname(os.path.dirname(os.path.abspath(__file__))) + os.sep,)


def warn(message: str, category: type[Warning] = UserWarning) -> None:
    """`warnings.warn` at the nearest frame outside sb3_mc and SB3 (whose `predict`, `learn` call ours)."""
    frame: FrameType | None = sys._getframe(1)
    level = 2
    while frame is not None and os.path.abspath(frame.f_code.co_filename).startswith(_LIBRARIES):
        frame, level = frame.f_back, level + 1
    warnings.warn(message, category, stacklevel=level)
