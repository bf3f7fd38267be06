"""`learn` steps per second against the same VecEnv stepped with random actions, in one process.

Each round measures both, alternating (raw stepping, then `learn`, on the same kind of VecEnv), after a
warm-up of half a round; the figures are medians over the rounds. The ratio `learn / raw` is what counts:
both halves run on the same machine at the same moment, so the noise of a shared machine mostly cancels.

    python bench/bench_learn_speed.py                      # 4x3 world and 100x100 open grid, 1024 envs
    python bench/bench_learn_speed.py --n-envs 4096 --worlds 4x3
    python bench/bench_learn_speed.py --algos mc off-policy prediction off-policy-prediction
    python bench/bench_learn_speed.py --worlds 100x100 --warm-up 20000   # later in training
    python bench/bench_learn_speed.py --worlds 100x100 --n-envs 4096 --memory 3000   # and its peak memory
    python bench/bench_learn_speed.py --worlds 4x3 --one-env             # one Gymnasium env in a DummyVecEnv
    # racing exploring starts past their warm-up of about 40M steps, against uniform ones:
    python bench/bench_learn_speed.py --worlds 30x30 --n-envs 256 --algos mc mc-racing --warm-up 180000 --vec-steps 8000
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time
import tracemalloc

import numpy as np

from envs import GridWorldVecEnv
from sb3_mc import MonteCarloControl, MonteCarloPrediction, OffPolicyMonteCarloControl
from sb3_mc.common.exploring_starts import random_starts_while_learning

GAMMA = 0.999
WORLDS = {
    "4x3": {},
    "30x30": {"rows": 30, "cols": 30, "terminals": {(0, 29): 1.0}, "start": (29, 0), "step_reward": -0.04},
    "100x100": {"rows": 100, "cols": 100, "terminals": {(0, 99): 1.0}, "start": (99, 0), "step_reward": -0.04},
}

ALGOS = ["mc", "mc-racing", "off-policy", "prediction", "off-policy-prediction"]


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
    if algo in ("mc", "mc-racing"):
        rule = "racing" if algo == "mc-racing" else "uniform"
        return MonteCarloControl("TabularPolicy", vec_env, gamma=GAMMA, seed=0, start_rule=rule)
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


def one_env(rounds: int, steps: int) -> None:
    """`learn` on one Gymnasium env (GridWorld4x3-v0 from its id, so in SB3's DummyVecEnv) against stepping the same
    kind of env, made by another model, with random actions (random starts on, as while learning)."""
    model = MonteCarloControl("TabularPolicy", "GridWorld4x3-v0", gamma=GAMMA, seed=0)
    other = MonteCarloControl("TabularPolicy", "GridWorld4x3-v0", gamma=GAMMA, seed=1).env
    pool = np.random.default_rng(0).integers(0, 4, size=(256, 1))
    model.learn(steps // 4)
    raws, learns = [], []
    for _ in range(rounds):
        other.reset()
        with random_starts_while_learning(other):
            start = time.perf_counter()
            for i in range(steps):
                other.step(pool[i % len(pool)])
            raws.append(steps / (time.perf_counter() - start))
        learns.append(learn_rate(model, steps))
    raw, learn = statistics.median(raws), statistics.median(learns)
    print(
        f"one env (DummyVecEnv): raw {raw / 1e3:6.1f}k steps/s  learn {learn / 1e3:6.1f}k steps/s  "
        f"ratio {learn / raw:.3f}"
    )


def memory(world: str, n_envs: int, vec_steps: int) -> None:
    """Peak memory of `learn` (tracemalloc, which sees numpy's buffers) and what the log of running episodes holds."""
    model = make_model("mc", GridWorldVecEnv(n_envs, seed=1, exploring_starts=True, **WORLDS[world]))
    tracemalloc.start()
    before = tracemalloc.get_traced_memory()[0]
    model.learn(vec_steps * n_envs)
    peak = tracemalloc.get_traced_memory()[1] - before
    tracemalloc.stop()
    log = model._log
    per_entry = log.states.itemsize + log.actions.itemsize + log.rewards.itemsize
    print(
        f"{world:>8} memory, {n_envs} envs, {vec_steps} vectorized steps: peak {peak / 1e6:.1f} MB above the model "
        f"before learn; the log keeps {per_entry} bytes per env per step in a ring of {log.capacity} steps "
        f"({log.capacity * n_envs * per_entry / 1e6:.1f} MB)"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--worlds", nargs="+", default=["4x3", "100x100"], choices=list(WORLDS))
    parser.add_argument("--algos", nargs="+", default=["mc"], choices=ALGOS)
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
    parser.add_argument("--one-env", action="store_true", help="also measure one Gymnasium env in a DummyVecEnv")
    parser.add_argument("--memory", type=int, default=0, help="also measure the peak memory of this many steps")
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
        if args.memory:
            memory(world, args.n_envs, args.memory)
    if args.one_env:
        one_env(args.rounds, 20_000)


if __name__ == "__main__":
    main()
