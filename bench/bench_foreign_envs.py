"""MonteCarloControl on envs nobody here wrote: steps, seconds, and the learned policy's exact value.

Each env is trained as a user would train it, through an env id or the env's own package, with defaults or
the documented settings, and the greedy policy is then judged by dynamic programming on the env's model:

- Gymnasium's toy-text envs by id (`MonteCarloControl("TabularPolicy", env_id)` makes them with
  `sb3_mc.ExploringStarts`): FrozenLake-v1 (4x4 and 8x8, slippery), Taxi-v4, CliffWalking-v1;
- gym-classics2 (PyPI), whose envs have no `P` and no settable `s`: exploring starts through
  `ExploringStarts(env, set_state=..., start_states=...)`, as its README section shows.

Printed per env: the median over seeds of env steps, seconds, the exact value of the greedy policy from the
env's start against the optimum, and the share of non-terminal states whose greedy action is optimal (ties
within 1e-9 of max Q* count). FrozenLake uses gamma = 0.99: at gamma = 1 the dynamic-programming optimum
(1.0 on 8x8) needs episodes far longer than the env's time limit, so it is not a target a time-limited learner
can reach; at 0.99 the optimum is what the limited episodes can earn.

`--refresh-returns None 1000` runs every case with each of MonteCarloControl's `refresh_returns` in turn.

Run: python bench/bench_foreign_envs.py [--seeds 3] [--only FrozenLake-v1 ...] [--refresh-returns None 1000]
"""

from __future__ import annotations

import argparse
import statistics
import time
import warnings
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
from refresh_option import add_refresh_argument
from stable_baselines3.common.env_util import make_vec_env

from sb3_mc import ExploringStarts, MonteCarloControl, dp
from sb3_mc.common.exploring_starts import make_env
from sb3_mc.common.start_states import reachable_states as _reachable_start_states


@dataclass
class Case:
    name: str
    env_id: str
    gamma: float
    steps: int
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    classics2: bool = False
    model_kwargs: dict[str, Any] = field(default_factory=dict)


CASES = [
    Case("FrozenLake-v1 4x4", "FrozenLake-v1", 0.99, 500_000),
    Case("FrozenLake-v1 8x8", "FrozenLake-v1", 0.99, 2_000_000, {"map_name": "8x8"}),
    Case("FrozenLake-v1 8x8, 8M steps", "FrozenLake-v1", 0.99, 8_000_000, {"map_name": "8x8"}),
    Case("Taxi-v4", "Taxi-v4", 1.0, 2_000_000),
    Case("Taxi-v4, cut_loops=False", "Taxi-v4", 1.0, 2_000_000, model_kwargs={"cut_loops": False}),
    Case("Taxi-v4, epsilon 0.05", "Taxi-v4", 1.0, 2_000_000, model_kwargs={"epsilon": 0.05}),
    Case("CliffWalking-v1", "CliffWalking-v1", 1.0, 200_000),
    Case("gym-classics2 ClassicGridworld-v1", "ClassicGridworld-v1", 1.0, 200_000, classics2=True),
    Case("gym-classics2 19Walk-v0", "19Walk-v0", 1.0, 100_000, classics2=True),
    Case(
        "gym-classics2 19Walk-v0, epsilon 0.1",
        "19Walk-v0",
        1.0,
        200_000,
        classics2=True,
        model_kwargs={"epsilon": 0.1, "exploring_starts": False},
    ),
    Case("gym-classics2 LMaze-v0", "LMaze-v0", 0.99, 400_000, classics2=True),
    Case("gym-classics2 CliffWalk-v1", "CliffWalk-v1", 1.0, 200_000, classics2=True),
]


# ------------------------------------------------------------------------------------ gym-classics2
def classics2_model(base: Any) -> dict:
    """gym-classics2's `model(state, action)` in Gymnasium's toy-text form P[s][a]."""
    return {
        s: {
            a: [(float(p), int(n), float(r), bool(d)) for n, r, d, p in zip(*base.model(s, a), strict=True)]
            for a in base.actions()
        }
        for s in base.states()
    }


def classics2_starts(base: Any) -> list[int]:
    goals = set(getattr(base, "goal_states", ()))
    return [s for s in base.states() if base.id2state(s) not in goals]


def classics2_put(env: gym.Env, observation: int) -> None:
    env.unwrapped.state = env.unwrapped.id2state(int(observation))


def classics2_randomised(env: gym.Env) -> ExploringStarts:
    return ExploringStarts(env, set_state=classics2_put, start_states=classics2_starts(env.unwrapped))


# ---------------------------------------------------------------------------------------- one run
def judge(case: Case, policy: np.ndarray) -> tuple[float, float, float]:
    """(start value of the policy, optimal start value, share of non-terminal states optimal)."""
    base = gym.make(case.env_id, **case.env_kwargs).unwrapped
    if case.classics2:
        model = classics2_model(base)
        start = np.zeros(len(model))
        start[[base.state2id(s) for s in base.start_states]] = 1.0
        states = np.array(classics2_starts(base))
    else:
        model = base.P
        start = np.asarray(base.initial_state_distrib, dtype=np.float64)
        states = _reachable_start_states(model, start)
    start = start / start.sum()
    solution = dp.policy_iteration(model, gamma=case.gamma)
    value = dp.policy_evaluation(model, policy, gamma=case.gamma)
    support = start > 0
    q = solution.Q[states]
    share = float(np.mean(q[np.arange(states.size), policy[states]] >= q.max(axis=1) - 1e-9))
    return float(start[support] @ value[support]), float(start[support] @ solution.V[support]), share


def make_training_env(case: Case, seed: int):
    """8 envs, as `sb3-mc train --n-envs 8` makes them: with exploring starts unless the case turns them off."""
    if case.classics2:
        wrapper = classics2_randomised if case.model_kwargs.get("exploring_starts", True) else None
        return make_vec_env(case.env_id, n_envs=8, seed=seed, wrapper_class=wrapper)
    exploring = case.model_kwargs.get("exploring_starts", True)
    return make_vec_env(
        lambda: make_env(case.env_id, exploring_starts=exploring, **case.env_kwargs), n_envs=8, seed=seed
    )


def run(case: Case, seed: int, **extra: Any) -> dict[str, float]:
    began = time.perf_counter()
    model = MonteCarloControl(
        "TabularPolicy", make_training_env(case, seed), gamma=case.gamma, seed=seed, **case.model_kwargs, **extra
    )
    model.learn(case.steps)
    seconds = time.perf_counter() - began
    value, optimum, share = judge(case, model.greedy_policy.copy())
    return {"steps": model.num_timesteps, "seconds": seconds, "value": value, "optimum": optimum, "share": share}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--only", nargs="*", default=None, help="names (prefixes) of the cases to run")
    add_refresh_argument(parser, default=[])
    args = parser.parse_args()
    refreshes = [{"refresh_returns": value} for value in args.refresh_returns]
    import gym_classics2

    if "19Walk-v0" not in gym.registry:
        gym_classics2.register()
    warnings.simplefilter("ignore", UserWarning)
    print(f"{'env':<40} {'steps':>10} {'seconds':>8} {'value':>9} {'optimum':>9} {'optimal share':>14}  solved")
    for case in CASES:
        if args.only and not any(case.name.startswith(o) for o in args.only):
            continue
        for extra in refreshes or [{}]:
            results = [run(case, seed, **extra) for seed in range(args.seeds)]
            name = case.name + "".join(f", refresh {value}" for value in extra.values())
            print_row(name, results)


def print_row(name: str, results: list[dict[str, float]]) -> None:
    """The medians over seeds of one case, and how many seeds are within 1e-3 of the optimum."""
    med = {k: statistics.median(r[k] for r in results) for k in results[0]}
    solved = sum(abs(r["value"] - r["optimum"]) <= 1e-3 * max(1.0, abs(r["optimum"])) for r in results)
    print(
        f"{name:<40} {med['steps']:>10,.0f} {med['seconds']:>8.1f} {med['value']:>9.4f} "
        f"{med['optimum']:>9.4f} {med['share']:>14.2f}  {solved}/{len(results)}",
        flush=True,
    )


if __name__ == "__main__":
    main()
