"""MonteCarloControl with exploring starts on Blackjack, judged exactly on the env's own deal.

The learned greedy policy's expected return is computed exactly (`sb3_mc.blackjack_model`: the infinite-deck
game is a finite MDP) from Gymnasium's own deal under Blackjack-v1's rules (`sab=True`, as `gym.make` has it),
and compared with the optimum and with Sutton & Barto's Figure 5.2 (share of its 200 cells that agree).

1. The real env: `make_vec_env("Blackjack-v1", n_envs=8, wrapper_class=ExploringStarts)`, 1M steps.
2. The native `BlackjackVecEnv(512, exploring_starts=True)`, 1M steps.
3. For contrast, exploring starts over the textbook's Example 5.3 hands only (sums 12-21): the hands of 4-11,
   which Gymnasium's deal does give, are never learnt.

`--refresh-returns None 1000` runs each part with each of MonteCarloControl's `refresh_returns` in turn.

Run: python bench/bench_blackjack.py [--seeds 2] [--vec-seeds 5] [--skip real] [--refresh-returns None 1000]
"""

from __future__ import annotations

import argparse
import statistics
import time
import warnings

from refresh_option import add_refresh_argument
from stable_baselines3.common.env_util import make_vec_env

from envs import BlackjackVecEnv
from sb3_mc import ExploringStarts, MonteCarloControl
from sb3_mc import blackjack_model as bm

STEPS = 1_000_000
EXAMPLE_5_3 = [(t, d, a) for t in range(12, 22) for d in range(1, 11) for a in (0, 1)]


def judge(model: MonteCarloControl) -> tuple[float, float]:
    """(exact value on Blackjack-v1's deal and rules, Figure 5.2 agreement) of the greedy policy."""
    policy = model.greedy_policy.copy()
    return bm.policy_start_value(policy, bm.Rules(sab=True)), bm.figure_5_2_agreement(policy)


def report(title: str, make_env, seeds: int, refresh_returns: int | None = None) -> None:
    optimum = bm.policy_start_value(bm.FIGURE_5_2_POLICY, bm.Rules(sab=True))
    print(f"\n{title}" + ("" if refresh_returns is None else f", refresh_returns={refresh_returns}"))
    print(" seed   value   gap to optimum   Figure 5.2   seconds   hands")
    gaps, agreements, seconds = [], [], []
    for seed in range(seeds):
        began = time.perf_counter()
        model = MonteCarloControl("TabularPolicy", make_env(seed), seed=seed, refresh_returns=refresh_returns)
        model.learn(STEPS)
        elapsed = time.perf_counter() - began
        value, agreement = judge(model)
        gaps.append(optimum - value)
        agreements.append(agreement)
        seconds.append(elapsed)
        print(
            f" {seed:4d}  {value:7.4f}  {optimum - value:15.4f}  {agreement:11.3f}  {elapsed:8.1f}  "
            f"{model._episode_num:,}"
        )
    print(
        f" median gap {statistics.median(gaps):.4f} (max {max(gaps):.4f}), Figure 5.2 agreement median "
        f"{statistics.median(agreements):.3f} (min {min(agreements):.3f}), {statistics.median(seconds):.1f} s"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=2, help="seeds on the real env (about 75 s each)")
    parser.add_argument("--vec-seeds", type=int, default=5, help="seeds on BlackjackVecEnv (about 2 s each)")
    parser.add_argument("--skip", nargs="*", default=[], choices=["real", "vec", "book"])
    add_refresh_argument(parser)
    args = parser.parse_args()
    warnings.simplefilter("ignore", UserWarning)
    optimum = bm.policy_start_value(bm.FIGURE_5_2_POLICY, bm.Rules(sab=True))
    print(
        f"optimum on Blackjack-v1 (sab=True): {optimum:.4f} a hand "
        f"(sab=False: {bm.policy_start_value(bm.FIGURE_5_2_POLICY):.4f}); {STEPS:,} steps per run"
    )
    for refresh in args.refresh_returns:
        parts(args, refresh)


def parts(args: argparse.Namespace, refresh: int | None) -> None:
    """The parts not skipped, with this refresh_returns."""
    if "real" not in args.skip:
        report(
            "[1] real Blackjack-v1, ExploringStarts, DummyVecEnv of 8",
            lambda seed: make_vec_env("Blackjack-v1", n_envs=8, seed=seed, wrapper_class=ExploringStarts),
            args.seeds,
            refresh,
        )
    if "vec" not in args.skip:
        report(
            "[2] BlackjackVecEnv(512, exploring_starts=True)",
            lambda seed: BlackjackVecEnv(512, seed=seed, exploring_starts=True),
            args.vec_seeds,
            refresh,
        )
    if "book" not in args.skip:
        report(
            "[3] BlackjackVecEnv(512), starts over Example 5.3's hands only (sums 12-21)",
            lambda seed: BlackjackVecEnv(512, seed=seed, start_states=EXAMPLE_5_3),
            args.vec_seeds,
            refresh,
        )


if __name__ == "__main__":
    main()
