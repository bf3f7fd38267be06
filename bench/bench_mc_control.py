"""MonteCarloControl on the 4x3 world: episodes and seconds to the optimal policy, and throughput.

1. 4x3 world, GridWorldVecEnv(n_envs=64, exploring_starts=True), gamma = 0.999, defaults otherwise, 10 seeds:
   a callback watches the greedy policy after every step, as a user would, records when it first equals the
   dynamic-programming optimum, and lets training go on to twice that many episodes to see that it stays.
   Then optimal *for good*: runs of 200,000 episodes, and the last episode after which a check found the greedy
   policy not optimal (the median and maximum over 10 seeds; bench_sample_floor.py says why they cannot be small).
2. The textbook per-episode MC ES (bench/textbook_mc_es.py) in the same process: episodes/s, and with
   --textbook-to-optimum the episodes and seconds it needs to reach the optimum.
3. Throughput of learn on GridWorldVecEnv(n_envs=1024).
4. learn on a DummyVecEnv of Gymnasium envs against stepping that same VecEnv with random actions.

Run: python bench/bench_mc_control.py  (add --quick for a short run)
     python bench/bench_mc_control.py --skip goal textbook throughput dummy --start-rule racing --seeds 20
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env

sys.path.insert(0, str(Path(__file__).resolve().parent))

from refresh_option import add_refresh_argument  # noqa: E402
from textbook_mc_es import textbook_mc_es  # noqa: E402

import envs  # noqa: E402
from sb3_mc import MonteCarloControl  # noqa: E402
from sb3_mc.common.exploring_starts import make_with_exploring_starts  # noqa: E402
from sb3_mc.dp import value_iteration  # noqa: E402

GAMMA = 0.999


class OptimalPolicyWatch(BaseCallback):
    """Checks the greedy policy after every step; stops at `factor` times the episodes of the first hit."""

    def __init__(self, optimal: np.ndarray, free: np.ndarray, factor: float = 2.0, max_episodes: int = 10**7):
        super().__init__()
        self.optimal, self.free, self.factor, self.max_episodes = optimal[free], free, factor, max_episodes
        self.first: tuple[int, int, float] | None = None
        self.checks = self.optimal_checks = 0
        self.final_ok = False

    def _on_training_start(self) -> None:
        self.start = time.perf_counter()

    def _on_step(self) -> bool:
        ok = bool(np.array_equal(self.model.greedy_policy[self.free], self.optimal))
        episodes = self.model._episode_num
        if ok and self.first is None:
            self.first = (episodes, self.num_timesteps, time.perf_counter() - self.start)
        if self.first is not None:
            self.checks += 1
            self.optimal_checks += ok
            if episodes >= self.factor * self.first[0]:
                self.final_ok = ok
                return False
        return episodes < self.max_episodes


def goal_runs(seeds: int, n_envs: int, budget: int, **model_kwargs) -> None:
    solution = value_iteration(envs.GridWorldEnv(), gamma=GAMMA)
    free = envs.GridWorldEnv().layout.start_states
    rows = []
    for seed in range(seeds):
        env = envs.GridWorldVecEnv(n_envs, seed=seed, exploring_starts=True)
        model = MonteCarloControl("TabularPolicy", env, gamma=GAMMA, seed=seed, **model_kwargs)
        watch = OptimalPolicyWatch(solution.policy, free)
        model.learn(budget, callback=watch)
        rows.append((seed, watch))
    settings = model_kwargs or "defaults"
    print(f"\n[1] 4x3 world, GridWorldVecEnv(n_envs={n_envs}, exploring_starts=True), gamma={GAMMA}, {settings}")
    print(" seed  episodes  timesteps  seconds | optimal at 2x  share of checks optimal after the first hit")
    reached = [w for _, w in rows if w.first is not None]
    for seed, w in rows:
        if w.first is None:
            print(f" {seed:4d}  not reached within {budget} timesteps")
            continue
        share = w.optimal_checks / max(w.checks, 1)
        print(f" {seed:4d}  {w.first[0]:8d}  {w.first[1]:9d}  {w.first[2]:7.3f} | {str(w.final_ok):>13}  {share:.3f}")
    if reached:
        med_eps = statistics.median(w.first[0] for w in reached)
        med_sec = statistics.median(w.first[2] for w in reached)
        print(
            f" reached in {len(reached)}/{seeds} seeds; median {med_eps:.0f} episodes, {med_sec:.3f} s; "
            f"optimal at twice the episodes in {sum(w.final_ok for w in reached)}/{len(reached)}"
        )


class ForGoodWatch(BaseCallback):
    """Checks the greedy policy after every step for `episodes` episodes: the first hit and the last miss."""

    def __init__(self, optimal: np.ndarray, free: np.ndarray, episodes: int, late: int = 20_000):
        super().__init__()
        self.optimal, self.free, self.episodes, self.late = optimal[free], free, episodes, late
        self.first: int | None = None
        self.last_miss = 0
        self.late_misses: set[int] = set()

    def _on_step(self) -> bool:
        greedy = self.model.greedy_policy[self.free]
        episodes = self.model._episode_num
        if np.array_equal(greedy, self.optimal):
            if self.first is None:
                self.first = episodes
        else:
            self.last_miss = episodes
            if episodes > self.late:
                self.late_misses.update(np.flatnonzero(greedy != self.optimal).tolist())
        return episodes < self.episodes


def for_good_runs(
    seeds: int,
    n_envs: int,
    episodes: int,
    start_rule: str = "uniform",
    first_seed: int = 0,
    refresh_returns: int | None = None,
) -> None:
    env = envs.GridWorldEnv()
    solution = value_iteration(env, gamma=GAMMA)
    free = env.layout.start_states
    firsts, last_misses, cells = [], [], set()
    for seed in range(first_seed, first_seed + seeds):
        vec = envs.GridWorldVecEnv(n_envs, seed=seed, exploring_starts=True)
        model = MonteCarloControl(
            "TabularPolicy", vec, gamma=GAMMA, seed=seed, start_rule=start_rule, refresh_returns=refresh_returns
        )
        watch = ForGoodWatch(solution.policy, free, episodes)
        model.learn(10**10, callback=watch)
        firsts.append(watch.first)
        last_misses.append(watch.last_miss)
        cells.update(env.layout.cell(int(free[i])) for i in watch.late_misses)
    reached = [f for f in firsts if f is not None]
    print(
        f"\n[1b] the same, runs of {episodes:,} episodes, start_rule={start_rule!r},"
        f" refresh_returns={refresh_returns}, "
        f"seeds {first_seed}-{first_seed + seeds - 1}: optimal for good after (episodes)"
    )
    print(f" first hit: {firsts}")
    print(f" last non-optimal check: {last_misses}")
    print(
        f" first hit in {len(reached)}/{seeds}, median {statistics.median(reached) if reached else None}; optimal for "
        f"good after a median of {statistics.median(last_misses):,.0f}, at most {max(last_misses):,}; cells still "
        f"flickering after 20,000 episodes: {sorted(cells)}"
    )


def textbook(episodes: int, to_optimum: bool, mc_episodes_per_second: float | None) -> None:
    env = gym.make("GridWorld4x3-v0", exploring_starts=True)
    solution = value_iteration(env, gamma=GAMMA)
    free = env.unwrapped.layout.start_states
    budget = 2_000_000 if to_optimum else episodes
    result = textbook_mc_es(env, GAMMA, solution.policy, free, budget, max_seconds=600 if to_optimum else 120)
    print("\n[2] textbook per-episode MC ES in plain Python (gym.make('GridWorld4x3-v0'), same process)")
    print(
        f" {result['episodes']} episodes in {result['seconds']:.2f} s: {result['episodes_per_second']:.0f} episodes/s,"
        f" {result['steps_per_second']:.0f} steps/s; reached the optimum at episode {result['reached_at_episode']}"
    )
    if mc_episodes_per_second:
        ratio = mc_episodes_per_second / result["episodes_per_second"]
        print(f" MonteCarloControl (64 envs) / textbook, episodes per second: {ratio:.0f}x")


def throughput(n_envs: int, steps: int, repeats: int) -> float:
    rates, episode_rates = [], []
    for seed in range(repeats):
        env = envs.GridWorldVecEnv(n_envs, seed=seed, exploring_starts=True)
        model = MonteCarloControl("TabularPolicy", env, gamma=GAMMA, seed=seed)
        start = time.perf_counter()
        model.learn(steps)
        elapsed = time.perf_counter() - start
        rates.append(model.num_timesteps / elapsed)
        episode_rates.append(model._episode_num / elapsed)
    print(f"\n[3] learn on GridWorldVecEnv(n_envs={n_envs}), {steps} timesteps x {repeats}")
    print(
        f" median {statistics.median(rates) / 1e6:.2f} M env steps/s "
        f"({', '.join(f'{r / 1e6:.2f}' for r in rates)}); {statistics.median(episode_rates):.0f} episodes/s"
    )
    return statistics.median(episode_rates)


def random_stepping(vec_env, steps: int, rng: np.random.Generator) -> float:
    vec_env.reset()
    n, a = vec_env.num_envs, vec_env.action_space.n
    pool = rng.integers(0, a, size=(64, n))
    start = time.perf_counter()
    for i in range(steps):
        vec_env.step(pool[i % 64])
    return steps * n / (time.perf_counter() - start)


def dummy_ratio(env_id: str, n_envs: int, steps: int, repeats: int, **kwargs) -> None:
    rng = np.random.default_rng(0)
    ratios, learn_rates, random_rates, env_shares = [], [], [], []
    for seed in range(repeats):
        vec_env = make_vec_env(lambda: make_with_exploring_starts(env_id, **kwargs), n_envs=n_envs, seed=seed)
        random_rate = random_stepping(vec_env, steps, rng)
        model = MonteCarloControl("TabularPolicy", vec_env, seed=seed, gamma=GAMMA)
        env_seconds = [0.0]
        step_wait = vec_env.step_wait

        def timed_step_wait(step_wait=step_wait, env_seconds=env_seconds):
            start = time.perf_counter()
            result = step_wait()
            env_seconds[0] += time.perf_counter() - start
            return result

        vec_env.step_wait = timed_step_wait
        start = time.perf_counter()
        model.learn(steps * n_envs)
        elapsed = time.perf_counter() - start
        learn_rate = model.num_timesteps / elapsed
        ratios.append(learn_rate / random_rate)
        learn_rates.append(learn_rate)
        random_rates.append(random_rate)
        env_shares.append(env_seconds[0] / elapsed)
    print(
        f" {env_id:<16} n_envs={n_envs:<2} random {statistics.median(random_rates):7.0f} steps/s, learn "
        f"{statistics.median(learn_rates):7.0f} steps/s: learn/random median {statistics.median(ratios):.2f} "
        f"({', '.join(f'{r:.2f}' for r in ratios)}); env.step's share of learn time {statistics.median(env_shares):.2f}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="fewer seeds and steps")
    parser.add_argument("--textbook-to-optimum", action="store_true", help="run the textbook baseline to the optimum")
    parts = ["goal", "for-good", "textbook", "throughput", "dummy"]
    parser.add_argument("--skip", nargs="*", default=[], choices=parts)
    parser.add_argument("--start-rule", default="uniform", choices=["uniform", "racing"], help="for the for-good runs")
    parser.add_argument("--seeds", type=int, default=None, help="seeds of the for-good runs (default 10, --quick 3)")
    parser.add_argument("--first-seed", type=int, default=0, help="the first seed of the for-good runs")
    add_refresh_argument(parser)  # for the for-good runs
    args = parser.parse_args()
    warnings.simplefilter("ignore", UserWarning)
    seeds = 3 if args.quick else 10
    if "goal" not in args.skip:
        goal_runs(seeds, 64, budget=3_000_000)
    if "for-good" not in args.skip:
        episodes = 20_000 if args.quick else 200_000
        for refresh in args.refresh_returns:
            for_good_runs(args.seeds or seeds, 64, episodes, args.start_rule, args.first_seed, refresh)
    rate = None
    if "throughput" not in args.skip:
        rate = throughput(1024, 1_000_000 if args.quick else 4_000_000, 3)
        rate = throughput(64, 500_000 if args.quick else 2_000_000, 3)
    if "textbook" not in args.skip:
        textbook(5_000 if args.quick else 20_000, args.textbook_to_optimum, rate)
    if "dummy" not in args.skip:
        print("\n[4] learn on a DummyVecEnv (exploring starts) against random actions on the same VecEnv")
        steps = 2_000 if args.quick else 10_000
        for n_envs in (1, 8):
            dummy_ratio("FrozenLake-v1", n_envs, steps, 3)
            dummy_ratio("GridWorld4x3-v0", n_envs, steps, 3)


if __name__ == "__main__":
    main()
