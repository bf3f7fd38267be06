"""`sb3-mc compare`'s public names (the command itself lives in `sb3_mc.cli.compare`, beside the other commands).

`from sb3_mc.compare import run_one, RunSpec, OneHotObservation, ...` and `python -m sb3_mc.compare` keep working.
"""

from sb3_mc.cli.compare.one_hot import OneHotEncoder, OneHotObservation, one_hot_space
from sb3_mc.cli.compare.runs import ALGOS, COLUMNS, DEFAULT_CONFIG, RunResult, RunSpec, run_one

__all__ = [
    "ALGOS",
    "COLUMNS",
    "DEFAULT_CONFIG",
    "OneHotEncoder",
    "OneHotObservation",
    "RunResult",
    "RunSpec",
    "one_hot_space",
    "run_one",
]
