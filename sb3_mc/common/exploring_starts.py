"""`ExploringStarts`: a wrapper that starts every episode in a uniformly random non-terminal state."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

SUPPORTED_ENVS = (
    "Gymnasium's toy-text envs with a model and a settable state (FrozenLake-v1, CliffWalking-v1, Taxi-v4, "
    "and sb3-mc's grid worlds) and Blackjack-v1"
)


def _reachable_start_states(model: dict, initial: np.ndarray) -> np.ndarray:
    """States reachable from the initial ones through transitions that do not end the episode.

    Those are the states an episode can really be in: it excludes holes and goals (entered only by a
    terminating move), CliffWalking's cliff cells (never entered) and Taxi's delivered-passenger states.
    """
    n = len(model)
    seen = np.zeros(n, dtype=bool)
    frontier = list(np.flatnonzero(initial > 0))
    seen[frontier] = True
    while frontier:
        s = frontier.pop()
        for outcomes in model[s].values():
            for prob, nxt, _reward, terminated in outcomes:
                if prob > 0 and not terminated and not seen[nxt]:
                    seen[nxt] = True
                    frontier.append(int(nxt))
    return np.flatnonzero(seen)


class ExploringStarts(gym.Wrapper):
    """Start every episode in a uniformly random non-terminal state (Sutton & Barto 5.3).

    - Toy-text envs (`unwrapped.P` and `unwrapped.s`): a uniform choice among the states reachable from the
      env's own start states without the episode ending; the env's state `s` is set to it.
    - Blackjack-v1: as in Sutton & Barto's Example 5.3, a uniformly random player sum 12-21, dealer's
      showing card 1-10 and usable ace; the dealer's hidden card is dealt as usual.

    Randomness comes from the env's generator, so `reset(seed=...)` makes the starts reproducible.
    `reset(options={"start": state})` still picks a given start on toy-text envs.
    """

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        base = env.unwrapped
        from gymnasium.envs.toy_text.blackjack import BlackjackEnv

        if isinstance(base, BlackjackEnv):
            self.kind = "blackjack"
            self.start_states = None
        elif hasattr(base, "P") and isinstance(env.observation_space, gym.spaces.Discrete):
            self.kind = "toy_text"
            initial = getattr(base, "initial_state_distrib", None)
            if initial is None:
                layout = getattr(base, "layout", None)
                initial = np.zeros(env.observation_space.n)
                initial[layout.start_states if layout is not None else 0] = 1.0
            self.start_states = _reachable_start_states(base.P, np.asarray(initial))
        else:
            raise ValueError(
                f"ExploringStarts does not know how to start {base!r} in a random state; it supports "
                f"{SUPPORTED_ENVS}. For other envs, randomise the start in the env's own reset()."
            )

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict]:
        start = (options or {}).get("start")
        if start is not None and self.kind == "toy_text":
            valid = isinstance(start, (int, np.integer)) and not isinstance(start, (bool, np.bool_))
            if not valid or int(start) not in set(self.start_states.tolist()):
                raise ValueError(
                    f"start state {start!r} is not a non-terminal state reachable from the env's starts; "
                    f"allowed: {self.start_states.tolist()}"
                )
            options = {k: v for k, v in options.items() if k != "start"} or None
        obs, info = self.env.reset(seed=seed, options=options)
        base = self.env.unwrapped
        rng = base.np_random
        if self.kind == "toy_text":
            state = int(start) if start is not None else int(rng.choice(self.start_states))
            base.s = state
            if hasattr(base, "lastaction"):
                base.lastaction = None
            return state, info
        return self._deal_blackjack(base, rng), info

    @staticmethod
    def _deal_blackjack(base: Any, rng: np.random.Generator) -> tuple[int, int, int]:
        from gymnasium.envs.toy_text.blackjack import draw_card, sum_hand, usable_ace

        player_sum = int(rng.integers(12, 22))
        dealer_card = int(rng.integers(1, 11))
        ace = bool(rng.integers(0, 2))
        if ace:
            hand = [1, player_sum - 11]
        elif player_sum <= 20:
            hand = [10, player_sum - 10]
        else:
            hand = [10, 9, 2]
        base.player = hand
        base.dealer = [dealer_card, draw_card(rng)]
        return sum_hand(base.player), base.dealer[0], int(usable_ace(base.player))


def make_env(env_id: str, exploring_starts: bool = False, **kwargs: Any) -> gym.Env:
    """`gym.make(env_id, **kwargs)`, with random start states when `exploring_starts` (see below)."""
    return make_with_exploring_starts(env_id, **kwargs) if exploring_starts else gym.make(env_id, **kwargs)


def make_with_exploring_starts(env_id: str, **kwargs: Any) -> gym.Env:
    """`gym.make(env_id)` with random starts: the grid worlds' own `exploring_starts=True`, else the wrapper.

    Envs the wrapper does not support (they may randomise their starts themselves) are returned as made.
    """
    import envs  # noqa: F401  (registers the grid worlds)

    spec = gym.spec(env_id)
    entry = spec.entry_point if isinstance(spec.entry_point, str) else ""
    if entry.startswith("envs.grid_world"):
        return gym.make(env_id, **{"exploring_starts": True, **kwargs})
    env = gym.make(env_id, **kwargs)
    try:
        return ExploringStarts(env)
    except ValueError:
        return env
