"""Env steps per second of GridWorldVecEnv against a DummyVecEnv of the scalar env, in one process.

Random actions are drawn ahead of time (a pool of batches cycled through) so that the figure is the
env's own speed. Pin to one core for the "one core" goal: `taskset -c 0 python bench/bench_vecenv.py`.
"""

from __future__ import annotations

import argparse
import statistics
import time

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env import DummyVecEnv

import envs  # noqa: F401  (registers the envs)
from envs import GridWorldVecEnv


def steps_per_second(vec_env, n_steps: int, pool: np.ndarray) -> float:
    vec_env.reset()
    start = time.perf_counter()
    for i in range(n_steps):
        vec_env.step(pool[i % len(pool)])
    return n_steps * vec_env.num_envs / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--n-envs", type=int, default=4096)
    parser.add_argument("--steps", type=int, default=2000, help="vectorized steps per native repeat")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--exploring-starts", action="store_true")
    args = parser.parse_args()

    rng = np.random.default_rng(0)
    pool = rng.integers(0, 4, size=(64, args.n_envs))
    native = GridWorldVecEnv(args.n_envs, seed=0, exploring_starts=args.exploring_starts)
    dummy = DummyVecEnv([lambda: gym.make("GridWorld4x3-v0", exploring_starts=args.exploring_starts)] * args.n_envs)
    dummy_steps = max(5, args.steps // 400)
    native_rates, dummy_rates = [], []
    for _ in range(args.repeats):
        native_rates.append(steps_per_second(native, args.steps, pool))
        dummy_rates.append(steps_per_second(dummy, dummy_steps, pool))
    native_median = statistics.median(native_rates)
    dummy_median = statistics.median(dummy_rates)
    print(f"n_envs={args.n_envs} exploring_starts={args.exploring_starts} repeats={args.repeats}")
    print(
        f"GridWorldVecEnv : median {native_median / 1e6:8.2f} M steps/s  (runs: "
        + ", ".join(f"{r / 1e6:.2f}" for r in native_rates)
        + ")"
    )
    print(
        f"DummyVecEnv     : median {dummy_median / 1e6:8.3f} M steps/s  (runs: "
        + ", ".join(f"{r / 1e6:.3f}" for r in dummy_rates)
        + ")"
    )
    print(f"ratio native / DummyVecEnv: {native_median / dummy_median:.0f}x")


if __name__ == "__main__":
    main()
