"""The 4x3 cleaning-robot world: the map, a few random steps, and its dynamic-programming solution."""

from __future__ import annotations

import gymnasium as gym

import envs  # noqa: F401  (registers GridWorld4x3-v0)
from sb3_mc.dp import value_iteration
from sb3_mc.text import grid_layout, policy_picture, side_by_side, utilities, value_picture


def main() -> None:
    env = gym.make("GridWorld4x3-v0", render_mode="ansi")
    layout = grid_layout(env)
    obs, _ = env.reset(seed=0)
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
    gamma = 1.0
    result = value_iteration(env, gamma=gamma)
    print(f"Dynamic programming (value iteration, gamma={gamma:g}):\n")
    print(
        side_by_side(
            policy_picture(layout, result.policy),
            value_picture(layout, utilities(layout, result.V, gamma)),
            titles=("optimal policy", "utilities U = R + gamma V"),
        )
    )


if __name__ == "__main__":
    main()
