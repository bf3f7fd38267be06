"""`BlackjackVecEnv`: Blackjack-v1's rules for many tables at once in numpy, as an SB3 VecEnv.

The real Blackjack-v1 steps at about 10,000 steps/s; Sutton & Barto's blackjack figures need millions of
hands. This env plays the same game (infinite deck, the `sab` and `natural` settings of Blackjack-v1, by
default `sab=True` as `gym.make("Blackjack-v1")` has it) with every step, the dealer's play included, done
in numpy over all tables at once.
"""

from __future__ import annotations

import dataclasses
import operator
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env.base_vec_env import VecEnvStepReturn

from envs.blackjack_model import (
    N_STATES,
    OBSERVATION_SPACE,
    blackjack_model,
    initial_distribution,
    reachable_states,
    state_indices,
)
from envs.checks import check_flag, check_seed, is_integer
from envs.copy_view import CopyView
from envs.native_vec_env import NativeVecEnv

Observation = tuple[int, int, int]

ALLOWED_STARTS = (
    "(sum, dealer card, usable ace) with a hard sum 4-21 and usable ace 0 or a soft sum 12-21 and usable ace 1, "
    "and a dealer card 1 (ace) to 10"
)
_START_SETTINGS = ("exploring_starts", "start_states", "initial_state_distrib")
_RULES_AND_SETTINGS = frozenset({"natural", "sab", "P", "observation_space", "action_space", *_START_SETTINGS})
_REACHABLE = frozenset(reachable_states())


def check_start_state(obs: Any) -> Observation:
    """Validate one start observation and return it as a tuple of ints (ValueError naming it otherwise).

    Its entries are integers (numpy integers too); a bool is not, so (13, 2, True) is refused.
    """
    try:
        values = tuple(operator.index(v) for v in obs)
    except TypeError:
        values = ()
    if not values or not all(is_integer(v) for v in obs):
        raise ValueError(f"start state {obs!r} is not a (sum, dealer card, usable ace) tuple of integers")
    if values not in _REACHABLE:
        raise ValueError(f"start state {obs!r} cannot occur in play; allowed: {ALLOWED_STARTS}")
    return values


def _start_arrays(states: Sequence[Observation]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(raw player total, player holds an ace, dealer card) of start observations, as consistent hands.

    A soft total t is an ace plus t - 11 (A+A for 12); a hard total is made without aces (4 = 2+2, 21 =
    10+9+2). A hard hand that holds an ace plays the same: its ace can never count 11 again.
    """
    sums, cards, aces = (np.array(part, dtype=np.int64) for part in zip(*states, strict=True))
    return sums - 10 * aces, aces.astype(bool), cards


class BlackjackTable(CopyView, gym.Env):  # type: ignore[override]  # a copy's shared attributes are read-only
    """Table `index` of a `BlackjackVecEnv` as a scalar env: what `get_attr`, `set_attr`, `env_method` act on.

    Its own `observation` (the hand: settable to any hand the player can hold, which the table then plays on
    from); the rules and settings all tables share (`sab`, `natural`, `exploring_starts`, `start_states`,
    `initial_state_distrib`, `P`, the spaces), read-only; any new attribute for this table only. The tables
    are not drawn: `render` is refused.
    """

    per_copy = ("observation",)

    @property
    def observation(self) -> Observation:
        return self._vec._observation_of(self._index)

    @observation.setter
    def observation(self, obs: Observation) -> None:
        self._vec._place(self._index, obs)

    def render(self) -> None:
        raise NotImplementedError(
            f"render: BlackjackVecEnv draws no tables (its render_mode is None), so table {self._index} has no "
            "picture; read its hand with get_attr('observation', indices=...)"
        )


class BlackjackVecEnv(NativeVecEnv):
    """`n_envs` Blackjack-v1 tables stepped together, as DummyVecEnv does.

    Observations are Blackjack-v1's ``(player sum, dealer's showing card, usable ace)``; a batch is a tuple of
    three int64 arrays of shape (n_envs,), exactly what DummyVecEnv returns for this Tuple space. Actions are
    0 = stick, 1 = hit. Finished tables deal again at once and report ``info["terminal_observation"]`` (a
    tuple of ints, as the real env gives it), ``info["TimeLimit.truncated"] = False`` and a Monitor-style
    ``info["episode"] = {"r", "l", "t"}``, so SB3's episode statistics work without a VecMonitor.

    Start states: Gymnasium's own deal (two cards each) by default; ``exploring_starts=True`` picks one of
    the 280 observations an agent can face uniformly (``envs.blackjack_model.reachable_states()``);
    ``start_states=[...]`` picks uniformly among the given observations (a repeated one counts twice), e.g.
    Example 5.3's sums 12-21 or the single Figure 5.3 state ``[(13, 2, 1)]``. The dealer's hidden card is
    always drawn from the deck. ``set_options({"start": (13, 2, 1)})`` fixes the start of the next
    explicit ``reset()`` only.

    ``get_attr``, ``set_attr`` and ``env_method`` act on each table as a scalar env (``BlackjackTable``): its
    ``observation`` (``set_attr("observation", (13, 2, 1), indices=[0])`` gives table 0 that hand now), the
    rules and settings all tables share (read-only), and attributes of its own.

    :param n_envs: number of tables
    :param seed: seed of the random generator (the same seed gives the same trajectories)
    :param exploring_starts: start uniformly in every state the agent can face
    :param start_states: observations to start uniformly among (not together with ``exploring_starts``)
    :param sab: Sutton & Barto's rule, as Blackjack-v1's `sab` (its default, True): a dealt natural (A+10) that
        sticks wins +1 unless the dealer also has one (a draw)
    :param natural: Blackjack-v1's `natural` (ignored with `sab`): a dealt natural's win pays 1.5
    """

    view_class = BlackjackTable
    action_legend = "0 stick, 1 hit"
    #: Measured (tracemalloc, a million tables) when every hand ends each step (1,327, with the last step's infos
    #: still held), rounded up: each finished hand has its own info dicts.
    bytes_per_copy = 1400
    world_names = _RULES_AND_SETTINGS
    max_episode_steps = None  # no time limit: a hand ends on its own within 18 steps (2+2, then 17 aces)

    def __init__(
        self,
        n_envs: int = 1,
        seed: int | None = None,
        exploring_starts: bool = False,
        start_states: Iterable[Observation] | None = None,
        sab: bool = True,
        natural: bool = False,
    ) -> None:
        n_envs, seed = self.check_n_envs(n_envs), check_seed(seed)  # first: before anything is built
        self.sab, self.natural = check_flag(sab, "sab"), check_flag(natural, "natural")
        exploring_starts = check_flag(exploring_starts, "exploring_starts")
        if exploring_starts and start_states is not None:
            raise ValueError("give exploring_starts=True (all 280 states) or start_states=[...], not both")
        self.exploring_starts = exploring_starts
        self.start_states = None if start_states is None else self._check_start_states(start_states)
        pool = reachable_states() if self.exploring_starts else self.start_states
        self._pool = None if pool is None else _start_arrays(pool)
        if pool is None:
            self._start_distribution = initial_distribution()
        else:
            indices = state_indices(*zip(*pool, strict=True))
            self._start_distribution = np.bincount(indices, minlength=N_STATES) / len(pool)
        self._start_distribution.setflags(write=False)
        super().__init__(n_envs, OBSERVATION_SPACE, spaces.Discrete(2), seed)
        n = self.num_envs
        self._raw = np.zeros(n, dtype=np.int64)  # player's total with aces counted 1
        self._has_ace = np.zeros(n, dtype=bool)
        self._show = np.ones(n, dtype=np.int64)  # dealer's showing card
        self._hidden = np.ones(n, dtype=np.int64)  # dealer's hidden card
        self._natural = np.zeros(n, dtype=bool)  # the player holds a dealt natural (A+10) and has not hit
        self._length = np.zeros(n, dtype=np.int64)
        self._actions = np.zeros(n, dtype=np.int64)
        self._deal(np.arange(n))

    @staticmethod
    def _check_start_states(start_states: Iterable[Observation]) -> list[Observation]:
        if isinstance(start_states, (str, bytes, Mapping)) or not isinstance(start_states, Iterable):
            raise ValueError(
                f"start_states must be a list of (sum, dealer card, usable ace) tuples, got {start_states!r}"
            )
        states = list(start_states)
        if not states:
            raise ValueError(f"start_states is empty; give at least one of {ALLOWED_STARTS}")
        if len(states) == 3 and all(isinstance(v, (int, np.integer)) for v in states):
            raise ValueError(f"start_states must be a list of observations; for one state write [{tuple(states)}]")
        return [check_start_state(obs) for obs in states]

    # ------------------------------------------------------------------------------------ the model
    @property
    def P(self) -> dict:
        """The exact toy-text model `P[s][a]` of these rules (`envs.blackjack_model.blackjack_model()`)."""
        return blackjack_model()

    @property
    def initial_state_distrib(self) -> np.ndarray:
        """Probability (704,) of each start state: Gymnasium's deal, or uniform over the start states."""
        return self._start_distribution

    # -------------------------------------------------------------------------------------- dealing
    def _cards(self, count: int) -> np.ndarray:
        """Cards from the infinite deck: 1-9 with probability 1/13 each, 10 with 4/13 (10, J, Q, K)."""
        return np.minimum(self._rng.integers(1, 14, size=count), 10)

    def _deal(self, idx: np.ndarray) -> None:
        """New hands for the tables `idx`: Gymnasium's deal, or a uniform pick from the start pool."""
        k = idx.size
        if self._pool is None:
            first, second = self._cards(k), self._cards(k)
            self._raw[idx] = first + second
            self._has_ace[idx] = (first == 1) | (second == 1)
            self._show[idx] = self._cards(k)
            self._natural[idx] = self._has_ace[idx] & (self._raw[idx] == 11)
        else:  # a chosen soft 21 is a hand reached in play, not a natural
            self._natural[idx] = False
            raw, has_ace, show = self._pool
            pick = self._rng.integers(0, raw.size, size=k)
            self._raw[idx] = raw[pick]
            self._has_ace[idx] = has_ace[pick]
            self._show[idx] = show[pick]
        self._hidden[idx] = self._cards(k)
        self._length[idx] = 0

    def _observations(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        usable = self._has_ace & (self._raw <= 11)
        return self._raw + 10 * usable, self._show.copy(), usable.astype(np.int64)

    def _observation_of(self, i: int) -> Observation:
        usable = int(self._has_ace[i] and self._raw[i] <= 11)
        return int(self._raw[i]) + 10 * usable, int(self._show[i]), usable

    def _start_all(self) -> None:
        self._deal(np.arange(self.num_envs))

    def _check_start(self, start: Any) -> Observation:
        return check_start_state(start)

    def _place(self, index: int, start: Any) -> None:
        """Give table `index` the hand `start` (a hand reached in play, never a dealt natural)."""
        raw, has_ace, show = _start_arrays([check_start_state(start)])
        self._raw[index], self._has_ace[index], self._show[index] = raw[0], has_ace[0], show[0]
        self._natural[index] = False

    # -------------------------------------------------------------------------------------- stepping
    def _dealer_scores(self, idx: np.ndarray) -> np.ndarray:
        """Play out the dealers of tables `idx` together: draw while below 17 (soft 17 stands); 0 = bust."""
        raw = self._show[idx] + self._hidden[idx]
        has_ace = (self._show[idx] == 1) | (self._hidden[idx] == 1)
        drawing = np.arange(idx.size)
        while drawing.size:
            total = raw[drawing] + 10 * (has_ace[drawing] & (raw[drawing] <= 11))
            drawing = drawing[total < 17]
            cards = self._cards(drawing.size)
            raw[drawing] += cards
            has_ace[drawing] |= cards == 1
        total = raw + 10 * (has_ace & (raw <= 11))
        return np.where(total > 21, 0, total)

    def _pay_naturals(self, stick: np.ndarray, rewards: np.ndarray) -> None:
        """Blackjack-v1's rules for a dealt natural that sticks: `sab` wins unless the dealer has one; `natural` 1.5."""
        naturals = stick[self._natural[stick]]
        if naturals.size == 0:
            return
        if self.sab:
            show, hidden = self._show[naturals], self._hidden[naturals]
            dealer_natural = ((show == 1) & (hidden == 10)) | ((show == 10) & (hidden == 1))
            rewards[naturals] = np.where(dealer_natural, 0.0, 1.0)
        elif self.natural:
            rewards[naturals] = np.where(rewards[naturals] == 1.0, 1.5, rewards[naturals])

    def step_wait(self) -> VecEnvStepReturn:
        hit = self._actions == 1
        cards = self._cards(self.num_envs)
        self._raw += np.where(hit, cards, 0)
        self._has_ace |= hit & (cards == 1)
        rewards = np.zeros(self.num_envs, dtype=np.float32)
        rewards[hit & (self._raw > 21)] = -1.0
        stick = np.flatnonzero(~hit)
        player_sum, show, usable = self._observations()
        if stick.size:
            rewards[stick] = np.sign(player_sum[stick] - self._dealer_scores(stick))
            self._pay_naturals(stick, rewards)
        self._natural &= ~hit
        dones = ~hit | (self._raw > 21)
        self._length += 1
        finished = np.flatnonzero(dones)
        # every reward before the last is 0, so the return of the hand is its last reward
        last = (player_sum[finished], show[finished], usable[finished])
        infos = self._step_infos(finished, last, None, rewards[finished].astype(np.float64), self._length[finished])
        if finished.size:
            self._deal(finished)
        return self._observations(), rewards, dones, infos

    # ------------------------------------------------------------------------- what the tables share
    def _world_value(self, name: str) -> Any:
        return getattr(self, name)

    def _spec(self) -> gym.envs.registration.EnvSpec | None:
        """Blackjack-v1 with these rules when the tables deal as it does; None with chosen starts (no id has them)."""
        if self._pool is not None:
            return None
        return dataclasses.replace(gym.spec("Blackjack-v1"), kwargs={"sab": self.sab, "natural": self.natural})

    def _fixed_advice(self, name: str) -> str:
        if name in _START_SETTINGS:
            return (
                "all tables deal by one rule; build BlackjackVecEnv(n_envs, exploring_starts=True) or "
                "BlackjackVecEnv(n_envs, start_states=[...]) instead, or give tables a hand with "
                "set_attr('observation', (sum, dealer card, usable ace), indices=...) now or "
                "set_options({'start': (sum, dealer card, usable ace)}) for the next reset()"
            )
        return (
            f"it is one of the rules and settings all {self.num_envs} tables share; build BlackjackVecEnv(n_envs, "
            "sab=..., natural=..., exploring_starts=..., start_states=...) with the ones you want"
        )

    def _missing_hint(self, name: str) -> str:
        if name in ("player", "dealer"):
            return (
                ": the tables keep their hands as totals in numpy, not as Blackjack-v1's card lists; a table's hand "
                "is its 'observation' (sum, dealer card, usable ace)"
            )
        return ""
