"""`learn` steps per second against the same VecEnv stepped with random actions, in one process.

Each round measures both, alternating (raw stepping, then `learn`, on the same kind of VecEnv), after a
warm-up of half a round; the figures are medians over the rounds. The ratio `learn / raw` is what counts:
both halves run on the same machine at the same moment, so the noise of a shared machine mostly cancels.

    python bench/bench_learn_speed.py                      # 4x3 world and 100x100 open grid, 1024 envs
    python bench/bench_learn_speed.py --n-envs 4096 --worlds 4x3
    python bench/bench_learn_speed.py --algos mc off-policy prediction off-policy-prediction
    python bench/bench_learn_speed.py --worlds 100x100 --warm-up 20000   # later in training
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time

import numpy as np

from envs import GridWorldVecEnv
from sb3_mc import MonteCarloControl, MonteCarloPrediction, OffPolicyMonteCarloControl

GAMMA = 0.999
WORLDS = {
    "4x3": {},
    "100x100": {"rows": 100, "cols": 100, "terminals": {(0, 99): 1.0}, "start": (99, 0), "step_reward": -0.04},
}


def raw_rate(vec_env: GridWorldVecEnv, n_steps: int, rng: np.random.Generator) -> float:
    """Env steps per second of `vec_env` stepped with random actions drawn ahead of time."""
    pool = rng.integers(0, vec_env.action_space.n, size=(64, vec_env.num_envs))
    vec_env.reset()
    start = time.perf_counter()
    for i in range(n_steps):
        vec_env.step(pool[i % len(pool)])
    return n_steps * vec_env.num_envs / (time.perf_counter() - start)


def make_model(algo: str, vec_env: GridWorldVecEnv):
    """A model of `algo` with its defaults (gamma 0.999) on `vec_env`."""
    if algo == "mc":
        return MonteCarloControl("TabularPolicy", vec_env, gamma=GAMMA, seed=0)
    if algo == "off-policy":
        return OffPolicyMonteCarloControl("TabularPolicy", vec_env, gamma=GAMMA, seed=0)
    n_actions = int(vec_env.action_space.n)
    uniform = np.full((vec_env.observation_space.n, n_actions), 1.0 / n_actions)
    if algo == "prediction":
        return MonteCarloPrediction(uniform, vec_env, gamma=GAMMA, seed=0)
    if algo == "off-policy-prediction":
        return MonteCarloPrediction(uniform, vec_env, gamma=GAMMA, behaviour_policy="uniform", seed=0)
    raise ValueError(f"unknown algo {algo!r}")


def learn_rate(model, n_steps: int) -> float:
    """Env steps per second of one `learn(n_steps)` call that goes on from where the last one stopped."""
    start_steps = model.num_timesteps
    start = time.perf_counter()
    model.learn(n_steps, reset_num_timesteps=False)
    return (model.num_timesteps - start_steps) / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--worlds", nargs="+", default=list(WORLDS), choices=list(WORLDS))
    parser.add_argument("--algos", nargs="+", default=["mc"])
    parser.add_argument("--n-envs", type=int, default=1024)
    parser.add_argument("--vec-steps", type=int, default=300, help="vectorized steps per half round")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument(
        "--warm-up",
        type=int,
        default=None,
        help="vectorized steps learnt before the rounds (default: half a round); later in training the episodes "
        "of the 100x100 grid are shorter and its updates more frequent",
    )
    args = parser.parse_args()
    print(f"machine: {platform.machine()}, python {platform.python_version()}, n_envs={args.n_envs}")
    rng = np.random.default_rng(0)
    for world in args.worlds:
        for algo in args.algos:
            raw_env = GridWorldVecEnv(args.n_envs, seed=0, exploring_starts=True, **WORLDS[world])
            model = make_model(algo, GridWorldVecEnv(args.n_envs, seed=1, exploring_starts=True, **WORLDS[world]))
            steps = args.vec_steps * args.n_envs
            raw_rate(raw_env, args.vec_steps // 2, rng)  # warm-up
            learn_rate(model, (args.vec_steps // 2 if args.warm_up is None else args.warm_up) * args.n_envs)
            raws, learns = [], []
            for _ in range(args.rounds):
                raws.append(raw_rate(raw_env, args.vec_steps, rng))
                learns.append(learn_rate(model, steps))
            raw, learn = statistics.median(raws), statistics.median(learns)
            print(
                f"{world:>8} {algo:>22}: raw {raw / 1e6:6.2f}M steps/s  learn {learn / 1e6:6.2f}M steps/s  "
                f"ratio {learn / raw:.3f}  (ratios per round: "
                + ", ".join(f"{b / a:.3f}" for a, b in zip(raws, learns, strict=True))
                + ")"
            )


if __name__ == "__main__":
    main()
