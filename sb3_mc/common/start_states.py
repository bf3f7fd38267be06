"""Where an env starts and which states an agent can face in it: one answer for exploring starts, the command
line and `compare`.

- `start_distribution(env)`: the env's own start over state indices (no exploring starts);
- `agent_states(env)`: the state indices a policy acts in (a grid world's free cells, every Blackjack hand,
  the states of a toy-text model reachable from the start without the episode ending);
- `reachable_states(P, start)`: that reachability, the one search over a model `P` in the package;
- `is_blackjack(env)`: whether an env plays Gymnasium's Blackjack (which has no `P`; its exact model is
  `sb3_mc.blackjack_model`).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from envs import blackjack_model
from envs.layout import GridLayout
from sb3_mc.common.tabular_spaces import StateIndexer

__all__ = [
    "agent_states",
    "blackjack_hands",
    "declared_start_distribution",
    "is_blackjack",
    "reachable_states",
    "start_distribution",
]

SAMPLED_RESETS = 100  # seeded resets that estimate the start of an env that does not declare it


def is_blackjack(env: Any) -> bool:
    """Whether `env` (through any wrappers) is Gymnasium's Blackjack env."""
    from gymnasium.envs.toy_text.blackjack import BlackjackEnv

    return isinstance(getattr(env, "unwrapped", None), BlackjackEnv)


def blackjack_hands() -> list[tuple[int, int, int]]:
    """Every (player sum, dealer card, usable ace) the player can face (`envs.blackjack_model.reachable_states`:
    hard 4-21 and soft 12-21, dealer 1-10), hard hands first, then by sum and dealer card: the order in which
    exploring starts draw them."""
    return sorted(blackjack_model.reachable_states(), key=lambda hand: (hand[2], hand[0], hand[1]))


def _layout(env: Any) -> GridLayout | None:
    layout = getattr(getattr(env, "unwrapped", None), "layout", None)
    return layout if isinstance(layout, GridLayout) else None


def reachable_states(model: dict | list | tuple, initial: np.ndarray) -> np.ndarray:
    """The states (sorted) reachable from those where `initial` > 0 through transitions that do not end the episode.

    Those are the states an episode can really be in: it excludes holes and goals (entered only by a
    terminating move), CliffWalking's cliff cells (never entered) and Taxi's delivered-passenger states.

    :param model: a toy-text model, `P[s][a] = [(prob, next_state, reward, terminated), ...]` (dicts or lists)
    :param initial: the start distribution over the states of `model`
    """
    n = len(model)
    seen = np.zeros(n, dtype=bool)
    frontier = [int(s) for s in np.flatnonzero(np.asarray(initial) > 0)]
    seen[frontier] = True
    while frontier:
        s = frontier.pop()
        actions = model[s]
        for outcomes in actions.values() if isinstance(actions, dict) else actions:
            for prob, nxt, _reward, terminated in outcomes:
                if prob > 0 and not terminated and not seen[nxt]:
                    seen[nxt] = True
                    frontier.append(int(nxt))
    return np.flatnonzero(seen)


def declared_start_distribution(env: gym.Env) -> np.ndarray | None:
    """The start an env says it has: a grid world's `layout.start_state`, a toy-text `initial_state_distrib`
    (normalised); None when it says nothing."""
    layout = _layout(env)
    if layout is not None:
        dist = np.zeros(layout.n_states)
        dist[int(layout.start_state)] = 1.0
        return dist
    initial = getattr(env.unwrapped, "initial_state_distrib", None)
    if initial is None:
        return None
    dist = np.asarray(initial, dtype=np.float64).reshape(-1)
    return dist / dist.sum()


def start_distribution(env: gym.Env, n_states: int | None = None) -> np.ndarray:
    """The env's own start distribution over state indices, without exploring starts.

    What the env declares (`declared_start_distribution`), else the share of `SAMPLED_RESETS` seeded resets
    starting in each state (this reseeds `env`: give it a probe env, not one that is about to be used).

    :param env: the env
    :param n_states: the number of state indices (default: those of its observation space)
    """
    declared = declared_start_distribution(env)
    if declared is not None:
        return declared
    indexer = StateIndexer(env.observation_space)
    dist = np.zeros(indexer.n_states if n_states is None else n_states)
    for seed in range(SAMPLED_RESETS):
        obs, _ = env.reset(seed=seed)
        dist[int(indexer.index(obs)[0][0])] += 1.0
    return dist / dist.sum()


def agent_states(env: gym.Env, start: np.ndarray | None = None) -> np.ndarray:
    """The state indices (sorted) where a policy acts in `env`.

    Grid worlds: the free cells (where their exploring starts start); Blackjack: every hand the player can
    hold; an env with a toy-text model `unwrapped.P`: the states reachable from `start` (default: the env's
    `start_distribution`) without the episode ending. ValueError for any other env.

    :param env: the env
    :param start: the start distribution to search from (toy-text models only)
    """
    layout = _layout(env)
    if layout is not None:
        return np.asarray(layout.start_states, dtype=np.int64)
    if is_blackjack(env):
        indexer = StateIndexer(env.observation_space)
        return np.unique([int(indexer.index(hand)[0][0]) for hand in blackjack_hands()])
    model = getattr(env.unwrapped, "P", None)
    if not isinstance(model, (dict, list, tuple)):
        raise ValueError(f"{env.unwrapped!r} has no toy-text model P: the states it can be in are not known")
    initial = start_distribution(env) if start is None else start
    return np.asarray(reachable_states(model, initial), dtype=np.int64)
