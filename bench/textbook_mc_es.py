"""The textbook baseline: Monte Carlo ES (Sutton & Barto 5.3) written per episode in plain Python.

First-visit, sample averages over the whole history, policy made greedy after every episode, one
scalar env stepped through the Gymnasium API. It is what a student would write from the pseudocode and
is the baseline that bench_mc_control.py measures sb3-mc against.
"""

from __future__ import annotations

import time

import gymnasium as gym
import numpy as np


def textbook_mc_es(
    env: gym.Env,
    gamma: float,
    optimal: np.ndarray,
    free: np.ndarray,
    max_episodes: int,
    max_seconds: float,
    seed: int = 0,
) -> dict[str, float | int | None]:
    """Run MC ES until the greedy policy is optimal (or a budget runs out); report episodes and seconds."""
    rng = np.random.default_rng(seed)
    n_states, n_actions = env.observation_space.n, env.action_space.n
    q = [[0.0] * n_actions for _ in range(n_states)]
    counts = [[0] * n_actions for _ in range(n_states)]
    policy = [0] * n_states
    free_list, optimal_list = free.tolist(), optimal.tolist()
    env.reset(seed=seed)
    start = time.perf_counter()
    steps = 0
    reached = None
    episode = 0
    while episode < max_episodes:
        episode += 1
        state, _ = env.reset()
        action = int(rng.integers(n_actions))
        trajectory = []
        while True:
            next_state, reward, terminated, truncated, _ = env.step(action)
            trajectory.append((state, action, reward))
            steps += 1
            if terminated or truncated or len(trajectory) >= 1000:
                break
            state = next_state
            action = policy[state]
        first_seen = {}
        for t, (s, a, _) in enumerate(trajectory):
            first_seen.setdefault((s, a), t)
        g = 0.0
        for t in range(len(trajectory) - 1, -1, -1):
            s, a, r = trajectory[t]
            g = gamma * g + r
            if first_seen[(s, a)] == t:
                counts[s][a] += 1
                q[s][a] += (g - q[s][a]) / counts[s][a]
                row = q[s]
                policy[s] = max(range(n_actions), key=row.__getitem__)
        if reached is None and all(policy[s] == optimal_list[s] for s in free_list):
            reached = episode
            break
        if time.perf_counter() - start > max_seconds:
            break
    elapsed = time.perf_counter() - start
    return {
        "episodes": episode,
        "steps": steps,
        "seconds": elapsed,
        "episodes_per_second": episode / elapsed,
        "steps_per_second": steps / elapsed,
        "reached_at_episode": reached,
    }
