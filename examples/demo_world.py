"""The 4x3 cleaning-robot world: the map, a few random steps, then Monte Carlo control against the optimum."""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

import envs
from sb3_mc import MonteCarloControl
from sb3_mc.dp import optimal_actions, value_iteration
from sb3_mc.text import grid_layout, policy_picture, side_by_side, utilities, value_picture

GAMMA = 1.0
TIMESTEPS = 2_000_000


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--no-train", action="store_true", help="only the world and its dynamic-programming solution")
    args = parser.parse_args()
    env = gym.make("GridWorld4x3-v0", render_mode="ansi")
    layout = grid_layout(env)
    env.reset(seed=0)
    print("The 4x3 world (- free, # obstacle, * terminal, O robot):\n")
    print(env.render())
    print("Five random steps:")
    for _ in range(5):
        action = int(env.action_space.sample())
        obs, reward, terminated, truncated, _ = env.step(action)
        print(f"  {envs.ACTION_NAMES[action]:<5} -> state {obs:2d}  reward {reward:+.2f}  terminated={terminated}")
        if terminated or truncated:
            break
    print()
    print(env.render())

    solution = value_iteration(env, gamma=GAMMA)
    if args.no_train:
        print(f"Dynamic programming (value iteration, gamma={GAMMA:g}):\n")
        print(
            side_by_side(
                policy_picture(layout, solution.policy),
                value_picture(layout, utilities(layout, solution.V, GAMMA)),
                titles=("optimal policy", "utilities U = R + gamma V"),
            )
        )
        return
    vec_env = envs.GridWorldVecEnv(64, seed=0, exploring_starts=True)
    model = MonteCarloControl("TabularPolicy", vec_env, gamma=GAMMA, seed=0)
    start = time.perf_counter()
    model.learn(TIMESTEPS)
    seconds = time.perf_counter() - start
    learned_v = model.q_table[np.arange(layout.n_states), model.greedy_policy]
    free = layout.start_states
    matches = int(optimal_actions(solution.Q)[free, model.greedy_policy[free]].sum())  # ties count
    print(
        f"MonteCarloControl with exploring starts, gamma={GAMMA:g}: {model.num_timesteps:,} steps, "
        f"{model._episode_num:,} episodes in {seconds:.1f} s\n"
    )
    print(
        side_by_side(
            policy_picture(layout, model.greedy_policy),
            policy_picture(layout, solution.policy),
            titles=("learned policy", "optimal policy (value iteration)"),
        )
    )
    print(f"\n{matches} of {free.size} free cells take an optimal action.\n")
    print(
        side_by_side(
            value_picture(layout, utilities(layout, learned_v, GAMMA)),
            value_picture(layout, utilities(layout, solution.V, GAMMA)),
            titles=("learned utilities U = R + gamma max_a Q", "optimal utilities (Russell & Norvig)"),
        )
    )


if __name__ == "__main__":
    main()
