"""The runs whose tables must not change when the learn loop does: fixed seeds, fixed step counts.

`tables(name)` learns one of `RUNS` and returns its tables; `tests/data/learn_reference.npz` holds what the
learn loop of version 0.1.0 (commit c4f5284) gave for each, written by running this file with `--write`.
`tests/test_learn_reference.py` compares the two.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import numpy as np

from envs import BlackjackVecEnv, GridWorldVecEnv
from sb3_mc import MonteCarloControl, MonteCarloPrediction, OffPolicyMonteCarloControl

REFERENCE = Path(__file__).parent / "data" / "learn_reference.npz"
OPEN_30X30 = {"rows": 30, "cols": 30, "terminals": {(0, 29): 1.0}, "start": (29, 0), "step_reward": -0.04}


def _uniform(n_states: int, n_actions: int) -> np.ndarray:
    return np.full((n_states, n_actions), 1.0 / n_actions)


def _build(name: str) -> tuple[Any, int]:
    """The model of run `name` and its steps."""
    if name == "mc_4x3_1024":
        return MonteCarloControl(
            "TabularPolicy", GridWorldVecEnv(1024, seed=1, exploring_starts=True), gamma=0.999, seed=0
        ), 400 * 1024
    if name == "mc_30x30_256":
        env = GridWorldVecEnv(256, seed=2, exploring_starts=True, **OPEN_30X30)
        return MonteCarloControl("TabularPolicy", env, gamma=0.999, seed=1), 1500 * 256
    if name == "mc_every_visit_epsilon_4x3_16":
        env = GridWorldVecEnv(16, seed=3, exploring_starts=True)
        return MonteCarloControl("TabularPolicy", env, gamma=0.99, first_visit=False, epsilon=0.1, seed=2), 60_000
    if name == "mc_frozen_lake_id":
        return MonteCarloControl("TabularPolicy", "FrozenLake-v1", gamma=0.99, seed=3), 40_000
    if name == "mc_blackjack_4096":
        return MonteCarloControl(
            "TabularPolicy", BlackjackVecEnv(4096, seed=4), exploring_starts=False, epsilon=0.05, seed=4
        ), 100 * 4096
    if name == "off_policy_4x3_256":
        env = GridWorldVecEnv(256, seed=5, exploring_starts=True)
        return OffPolicyMonteCarloControl("TabularPolicy", env, gamma=0.999, seed=5), 400 * 256
    if name == "prediction_30x30_64":
        env = GridWorldVecEnv(64, seed=6, exploring_starts=True, **OPEN_30X30)
        return MonteCarloPrediction(_uniform(900, 4), env, gamma=0.99, seed=6), 2000 * 64
    if name == "off_policy_prediction_4x3_64":
        env = GridWorldVecEnv(64, seed=7, exploring_starts=True)
        target = np.eye(4)[[1, 1, 1, 0, 0, 0, 0, 0, 0, 3, 3, 3]]
        return MonteCarloPrediction(target, env, gamma=0.999, behaviour_policy="uniform", seed=7), 500 * 64
    raise KeyError(name)


RUNS = (
    "mc_4x3_1024",
    "mc_30x30_256",
    "mc_every_visit_epsilon_4x3_16",
    "mc_frozen_lake_id",
    "mc_blackjack_4096",
    "off_policy_4x3_256",
    "prediction_30x30_64",
    "off_policy_prediction_4x3_64",
)


def tables(name: str) -> dict[str, np.ndarray]:
    """The tables of run `name` after its steps, learnt in two `learn` calls (the second goes on)."""
    model, steps = _build(name)
    model.learn(steps // 2)
    model.learn(steps - steps // 2, reset_num_timesteps=False)
    out = {key: np.asarray(value).copy() for key, value in model.policy.state_dict().items()}
    out["num_timesteps"] = np.asarray(model.num_timesteps)
    out["episodes"] = np.asarray(model._episode_num)
    out["updates"] = np.asarray(model._n_updates)
    return out


if __name__ == "__main__":
    if sys.argv[1:] != ["--write"]:
        raise SystemExit("usage: python tests/learn_reference.py --write")
    arrays = {f"{name}/{key}": value for name in RUNS for key, value in tables(name).items()}
    np.savez_compressed(REFERENCE, **arrays)
    print(f"wrote {REFERENCE}: {len(arrays)} arrays")
