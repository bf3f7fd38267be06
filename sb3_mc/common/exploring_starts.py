"""`ExploringStarts`: a wrapper that starts every episode in a uniformly random state (Sutton & Barto 5.3).

Exploring starts need every state the agent can face to be a possible start, so that a policy learnt with
them is good wherever the env itself starts. The wrapper knows how to put three kinds of env in a state:

- Gymnasium's toy-text envs and sb3-mc's grid worlds (a model `unwrapped.P` and a state `unwrapped.s`):
  the states reachable from the env's own starts without the episode ending;
- Blackjack-v1: every hand the player can hold (hard totals 4-21, soft totals 12-21) against every dealer
  card 1-10, the dealer's hidden card dealt as usual;
- any other env, given `set_state(env, observation)` that puts it in the state of an observation after a
  reset, and `start_states` (the observations to start from; all of the observation space by default).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from typing import Any, cast

import gymnasium as gym
import numpy as np

from sb3_mc.common import user_warnings
from sb3_mc.common.start_states import agent_states, blackjack_hands, declared_start_distribution, is_blackjack
from sb3_mc.common.tabular_spaces import StateIndexer, check_tabular_spaces

__all__ = [
    "HOW_TO_RANDOMISE",
    "ExploringStarts",
    "blackjack_hands",
    "fixed_start_message",
    "is_grid_world_id",
    "make_env",
    "make_with_exploring_starts",
    "random_starts_while_learning",
    "starts_are_random",
    "starts_only_while_learning",
]

SUPPORTED_ENVS = (
    "Gymnasium's toy-text envs with a model and a settable state (FrozenLake-v1, CliffWalking-v1, Taxi-v4, "
    "and sb3-mc's grid worlds) and Blackjack-v1; any other tabular env given set_state=(env, observation) -> None "
    "and start_states=[observations]"
)

SetState = Callable[[gym.Env, Any], Any]

HOW_TO_RANDOMISE = (
    "wrap the env in sb3_mc.ExploringStarts (toy-text envs with a model, sb3-mc's grid worlds and Blackjack-v1 "
    "work as they are; any other env with set_state=... and start_states=..., see its docstring) or use the grid "
    "world's exploring_starts=True"
)


def fixed_start_message(algorithm: str | None, where: str, control: bool = True) -> str:
    """The warning for exploring starts that cannot happen; `control`: the algorithm learns a policy and has an
    epsilon to offer (prediction evaluates a given policy and has none)."""
    who = f"{algorithm}: " if algorithm else ""
    learnt = "the values (and the greedy actions)" if control else "the values"
    other = "; or set epsilon > 0 (every action of every episode explores)" if control else ""
    return (
        f"{who}exploring_starts=True, but {where}: only the first action of each episode is explored, so {learnt} "
        f"of states off the policy's path are never learnt. To randomise the starts, {HOW_TO_RANDOMISE}{other}."
    )


def _blackjack_cards(total: int, ace: int) -> list[int]:
    """Cards that make a hand of this total (ace counted 11 if `ace`), so that later hits follow the rules.

    A soft 21 is dealt as three cards (A, 5, 5), not as a natural: under Blackjack-v1's default `sab=True` a
    natural pays by its own rule, which a hand reached in play never does.
    """
    if ace:
        return [1, 5, 5] if total == 21 else [1, total - 11]
    if total <= 11:
        return [2, total - 2]
    if total <= 20:
        return [10, total - 10]
    return [10, 9, 2]


def _initial_distribution(env: gym.Env) -> np.ndarray:
    """Where an env with a model `P` starts, checking that it keeps its state as toy-text envs do.

    Gymnasium's toy-text envs give `initial_state_distrib`, sb3-mc's grid worlds their layout's start; any
    other such env is reset once here, and must then be in `unwrapped.s` with observations 0..n-1 (the
    indices of `P`), since that is where the wrapper puts it. ValueError otherwise: setting `s` would not
    move it, and every episode would silently start where the env left it.
    """
    base, space = env.unwrapped, env.observation_space
    assert isinstance(space, gym.spaces.Discrete)  # only toy-text envs come here, their space checked Discrete
    declared = declared_start_distribution(env)
    if declared is not None and getattr(base, "layout", None) is not None:
        return declared  # a grid world: its state is set through `s` by design
    how = "pass set_state=(env, observation) -> None and start_states=[...]"
    if int(space.start) != 0:
        raise ValueError(
            f"{base!r} has a model P, but its observations {space} are not P's states 0..{space.n - 1}: "
            f"ExploringStarts cannot tell which state an observation is; {how}"
        )
    first, _ = env.reset()
    state = getattr(base, "s", None)
    if state is None or int(state) != int(first):
        raise ValueError(
            f"{base!r} has a model P but does not keep its state in unwrapped.s as toy-text envs do (after reset "
            f"the observation is {first!r} and s is {state!r}): ExploringStarts cannot put it in a chosen state; "
            f"{how}"
        )
    if declared is not None:
        return declared
    initial = np.zeros(space.n)
    initial[int(first)] = 1.0
    return initial


class ExploringStarts(gym.Wrapper):
    """Start every episode in a uniformly random state the agent can face (Sutton & Barto 5.3).

    Randomness comes from the env's own generator, so `reset(seed=...)` makes the starts reproducible;
    `reset(options={"start": observation})` starts in a given state. See the module docstring for the envs it
    knows; for any other tabular env pass both of:

    :param env: the env to wrap
    :param set_state: `set_state(env, observation)`, called after the env's own reset, puts the env in the state
        of that observation (it receives this wrapper's inner env; reach the base env with `env.unwrapped`)
    :param start_states: the observations to start from, uniformly (default: the reachable non-terminal states
        of a toy-text model, every Blackjack hand, or every observation of the space for a `set_state` env).
        Leave out terminal states: an episode that starts in one would begin after it has ended.
    """

    def __init__(
        self, env: gym.Env, set_state: SetState | None = None, start_states: Iterable[Any] | None = None
    ) -> None:
        super().__init__(env)
        if set_state is not None and not callable(set_state):
            raise ValueError(f"set_state must be a callable (env, observation) -> None, got {set_state!r}")
        self.indexer = StateIndexer(env.observation_space)
        base = env.unwrapped
        self._set_state = set_state
        if set_state is not None:
            self.kind = "custom"
            default = None
        elif is_blackjack(base):
            self.kind = "blackjack"
            default = blackjack_hands()
        elif hasattr(base, "P") and isinstance(env.observation_space, gym.spaces.Discrete):
            self.kind = "toy_text"
            default = agent_states(env, start=_initial_distribution(env)).tolist()
        else:
            raise ValueError(
                f"ExploringStarts does not know how to put {base!r} in a chosen state; it supports {SUPPORTED_ENVS}. "
                "Pass set_state and start_states, or randomise the start in the env's own reset()."
            )
        if start_states is None and default is None:
            default = [self.indexer.observation(s) for s in range(self.indexer.n_states)]
        chosen = default if start_states is None else list(start_states)
        assert chosen is not None  # without start_states, default was filled in just above
        self._starts = self._check_starts(chosen, allowed=None if start_states is None else default)
        self._start_index = {int(i): k for k, i in enumerate(self._start_ids.tolist())}
        #: False: episodes start where the env starts them (a model switches this with `learn`, see below)
        self.active = True

    def _check_starts(self, starts: list[Any], allowed: list[Any] | None) -> list[Any]:
        if not starts:
            raise ValueError("start_states is empty: give at least one observation to start from")
        ids = []
        for obs in starts:
            try:
                index, batch = self.indexer.index(obs)
            except ValueError as error:
                raise ValueError(
                    f"start state {obs!r} is not an observation of {self.observation_space}: {error}"
                ) from None
            if batch:
                raise ValueError(f"start state {obs!r} must be one observation, not a batch")
            ids.append(int(index[0]))
        if allowed is not None:
            allowed_ids = {int(self.indexer.index(o)[0][0]) for o in allowed}
            bad = [o for o, i in zip(starts, ids, strict=True) if i not in allowed_ids]
            if bad:
                raise ValueError(
                    f"start states {bad[:5]} are not states the agent can face in this env (non-terminal, reachable "
                    f"from its own starts); allowed: {sorted(allowed, key=str)[:40]}"
                )
        self._start_ids = np.array(ids, dtype=np.int64)
        return [self.indexer.observation(i) for i in ids]

    @property
    def start_states(self) -> np.ndarray:
        """The state indices episodes start from (the observation's index in the space)."""
        return self._start_ids

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict]:
        start = (options or {}).get("start")
        if start is not None:
            start = self._given_start(start)
            assert options is not None  # the start came from them
            options = {k: v for k, v in options.items() if k != "start"} or None
        obs, info = self.env.reset(seed=seed, options=options)
        if start is None and not self.active:
            return obs, info
        if start is None:
            start = self._starts[int(self.env.unwrapped.np_random.integers(len(self._starts)))]
        return self._put(start), info

    def placeable_starts(self) -> np.ndarray:
        """The observations `place_start` (and `reset(options={"start": ...})`) can put the env in."""
        return np.asarray(self._starts)

    def place_start(self, start: Any) -> Any:
        """Put the env in the state of observation `start` now, for an episode that has just been reset and has
        not taken a step (a learner that picks its starts after a VecEnv's own reset); the new observation.

        :param start: one of `placeable_starts()` (a ValueError names what is allowed otherwise)
        """
        return self._put(self._given_start(start))

    def _put(self, start: Any) -> Any:
        """Put the env, just reset, in the state of observation `start` (checked); its observation."""
        base: Any = self.env.unwrapped  # a toy-text env keeps its state in `s` (checked on wrapping)
        if self.kind == "toy_text":
            base.s = int(start)
            if hasattr(base, "lastaction"):
                base.lastaction = None
            return int(start)
        if self.kind == "blackjack":
            return self._deal_blackjack(base, start)
        assert self._set_state is not None  # the kind is "custom"
        result = self._set_state(self.env, start)
        return start if result is None else result

    def _given_start(self, start: Any) -> Any:
        bad_type = isinstance(start, (bool, np.bool_)) or isinstance(start, str)
        try:
            index = None if bad_type else int(self.indexer.index(start)[0][0])
        except (ValueError, TypeError):
            index = None
        if index is None or index not in self._start_index:
            raise ValueError(
                f"start state {start!r} is not one of this wrapper's start states; allowed: "
                f"{sorted(self._starts, key=str)[:40]}"
            )
        return self._starts[self._start_index[index]]

    @staticmethod
    def _deal_blackjack(base: Any, hand: tuple[int, int, int]) -> tuple[int, int, int]:
        from gymnasium.envs.toy_text.blackjack import draw_card

        total, dealer_card, ace = hand
        base.player = _blackjack_cards(int(total), int(ace))
        base.dealer = [int(dealer_card), draw_card(base.np_random)]
        return base._get_obs()


def make_env(env_id: str, exploring_starts: bool = False, **kwargs: Any) -> gym.Env:
    """`gym.make(env_id, **kwargs)`, with random start states when `exploring_starts` (see below), for a model.

    An env that cannot be given random starts here is made as it is, without a warning: the model learning on it
    finds out whether its own reset randomises the start (many envs do) and warns only if it does not.
    """
    if exploring_starts:
        return make_with_exploring_starts(env_id, warn=False, **kwargs)
    return gym.make(env_id, **kwargs)


def is_grid_world_id(env_id: str) -> bool:
    """Whether an id (also `module:Id`) names one of sb3-mc's grid worlds."""
    from sb3_mc.common.env_ids import env_spec

    entry = env_spec(env_id).entry_point
    return isinstance(entry, str) and entry.startswith("envs.grid_world")


def make_with_exploring_starts(env_id: str, warn: bool = True, **kwargs: Any) -> gym.Env:
    """`gym.make(env_id)` with random starts: the grid worlds' own `exploring_starts=True`, else the wrapper.

    An env the wrapper cannot put in a chosen state is returned as made, with a warning (unless `warn` is
    False) that says how to randomise its starts.
    """
    if is_grid_world_id(env_id):
        return gym.make(env_id, **{"exploring_starts": True, **kwargs})
    env = gym.make(env_id, **kwargs)
    try:
        check_tabular_spaces(env.observation_space, env.action_space)
    except ValueError:
        return env  # not a tabular env: the algorithm says so
    try:
        return ExploringStarts(env)
    except ValueError:
        if warn:
            user_warnings.warn(
                fixed_start_message(
                    None,
                    f"{env_id} is made without random starts (sb3_mc.ExploringStarts cannot put it in a chosen "
                    "state by itself)",
                )
            )
        return env


def _layers(env: gym.Env) -> Iterator[gym.Env]:
    """The env and each env it wraps, outermost first, the base env last."""
    while isinstance(env, gym.Wrapper):
        yield env
        env = env.env
    yield env


def _exploring_starts_wrapper(env: gym.Env) -> ExploringStarts | None:
    return next((layer for layer in _layers(env) if isinstance(layer, ExploringStarts)), None)


def starts_are_random(env: Any) -> bool:
    """Whether an env made here starts in random states (wrapped, or a grid world with exploring starts)."""
    if isinstance(env, gym.Env):
        return _exploring_starts_wrapper(env) is not None or bool(getattr(env.unwrapped, "exploring_starts", False))
    return False


#: Marks the layer of an env that a model made with random starts (see `starts_only_while_learning`).
_LEARNING_ONLY = "_sb3_mc_random_starts_while_learning"


def starts_only_while_learning(env: gym.Env) -> gym.Env:
    """Mark an env a model made from an id so that its random starts are on only inside `learn`.

    Exploring starts are a way of learning, not part of the env: outside `learn`, `model.get_env()` (what
    `evaluate_policy(model, model.get_env())` and an enjoy loop play) starts where the env itself starts.
    The starts are switched off here, and on inside `random_starts_while_learning`.
    """
    if starts_are_random(env):
        vars(env)[_LEARNING_ONLY] = True
        _switch(env, False)
    return env


@contextmanager
def random_starts_while_learning(env: Any) -> Iterator[None]:
    """The random starts of the envs marked by `starts_only_while_learning` in a (Vec)Env, on for the block."""
    _set_marked(env, True)
    try:
        yield
    finally:
        _set_marked(env, False)


def _set_marked(env: Any, on: bool) -> None:
    from stable_baselines3.common.vec_env import DummyVecEnv, VecEnvWrapper

    while isinstance(env, VecEnvWrapper):
        env = env.venv
    for outer in env.envs if isinstance(env, DummyVecEnv) else [env]:
        if not isinstance(outer, gym.Env):
            continue
        marked = next((layer for layer in _layers(outer) if vars(layer).get(_LEARNING_ONLY)), None)
        if marked is not None:
            _switch(marked, on)


def _switch(env: gym.Env, on: bool) -> None:
    wrapper = _exploring_starts_wrapper(env)
    if wrapper is not None:
        wrapper.active = on
    else:
        cast(Any, env.unwrapped).exploring_starts = on  # an env with its own exploring starts (a grid world)
