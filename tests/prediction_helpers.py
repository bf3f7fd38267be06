"""What the tests of `sb3_mc.MonteCarloPrediction` (on and off policy) share: comparing models, softening policies."""

from __future__ import annotations

import numpy as np

from sb3_mc import MonteCarloPrediction


def assert_same_estimates(a: MonteCarloPrediction, b: MonteCarloPrediction) -> None:
    np.testing.assert_array_equal(a.visit_counts, b.visit_counts)
    np.testing.assert_array_equal(a.values, b.values)  # NaNs compare equal here


def soft(policy: np.ndarray, best: float, n_actions: int = 4) -> np.ndarray:
    """Probabilities (n_states, n_actions): `best` on the policy's action, the rest shared by the others."""
    table = np.full((policy.size, n_actions), (1.0 - best) / (n_actions - 1))
    table[np.arange(policy.size), policy] = best
    return table
