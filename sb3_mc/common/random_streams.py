"""The random streams of an algorithm's seed: the env's, the algorithm's and the policy's, apart from each other."""

from __future__ import annotations

import numpy as np

__all__ = ["algorithm_stream", "global_seed", "policy_stream"]


def algorithm_stream(seed: int) -> np.random.SeedSequence:
    """The algorithm's own random stream for `seed`: apart from `default_rng(seed)`, which the native VecEnvs
    (and any env seeded alike) use, so that exploration is never the env's own noise drawn a second time."""
    return np.random.SeedSequence(seed, spawn_key=(0,))


def policy_stream(seed: int) -> np.random.SeedSequence:
    """The policy's stream for `seed` (its stochastic `predict`), apart from the env's and the algorithm's."""
    return np.random.SeedSequence(seed, spawn_key=(1,))


def global_seed() -> int:
    """A seed drawn from NumPy's global generator (what SB3's global `set_random_seed` seeds)."""
    return int(np.random.randint(0, 2**31 - 1))
