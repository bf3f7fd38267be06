"""The exact model of Gymnasium's Blackjack-v1 (infinite deck), for every setting of its `sab` and `natural` rules.

Blackjack-v1 has no ``P``, but with an infinite deck (cards 1-9 with probability 1/13 each, 10 with 4/13)
the game is a small finite MDP on its own observations ``(player sum, dealer's showing card, usable ace)``:
the dealer's hidden card is independent of everything the player sees, and a hand whose ace is not usable
behaves exactly like one without an ace (its raw total is at least 12, so the ace can never count 11 again).
This module writes that MDP down in Gymnasium's toy-text form, ``P[s][a] = [(prob, next_state, reward,
terminated), ...]``, over 704 state indices: row-major over the observation space ``(32, 11, 2)``, i.e.
``player_sum * 22 + dealer_card * 2 + usable_ace``, the numbering a tabular agent gives a Tuple of Discrete
spaces. Dynamic programming on it gives the exact values that Monte Carlo estimates are judged against.

Actions: 0 = stick, 1 = hit. Stick plays out the dealer (draws while its total is below 17, an ace counting
11 when that does not bust, so it stands on soft 17) and ends the hand with -1, 0 or +1; the next state is
the unchanged observation, as the real env returns it. Hit adds a card; a bust ends the hand with -1 and the
next state is the bust observation (a hard sum 22-31), again as the real env returns it.

Index states that cannot occur when the agent has to act (player sum below 4, dealer card 0, a usable ace
with a sum below 12, sums above 21, i.e. the bust observations) terminate at once with reward 0 under both
actions, so their value is 0 and they never influence a reachable state.

The rules `sab` (Sutton & Barto's: a natural, A+10 as the first two cards, wins unless the dealer has one
too; `gym.make("Blackjack-v1")` sets it) and `natural` (a natural's win pays 1.5) change only what sticking
on a *dealt* natural pays. A soft 21 reached by hitting is no natural, and the observation cannot tell the
two apart, so `P` describes every hand after the deal (the same under all rules), and `start_value` adds the
rules' payoff of the naturals in the deal.

Only numpy and Gymnasium's spaces are needed here, so the env package can use the model without the agents.
"""

from __future__ import annotations

from functools import cache
from typing import Any, NamedTuple

import numpy as np
from gymnasium import spaces

__all__ = [
    "CARD_PROBS",
    "CARD_VALUES",
    "DEALER_SCORES",
    "FIGURE_5_2_POLICY",
    "HIT",
    "N_STATES",
    "OBSERVATION_SPACE",
    "STICK",
    "Rules",
    "blackjack_model",
    "dealer_distribution",
    "figure_5_2_agreement",
    "figure_5_2_cells",
    "initial_distribution",
    "natural_stick_value",
    "observation_of",
    "reachable_states",
    "start_value",
    "state_index",
    "state_indices",
    "threshold_policy",
]

STICK, HIT = 0, 1
_SIZES = (32, 11, 2)  # player sum, dealer's showing card, usable ace
OBSERVATION_SPACE = spaces.Tuple(tuple(spaces.Discrete(n) for n in _SIZES))
CARD_VALUES = np.arange(1, 11)
CARD_PROBS = np.array([1 / 13] * 9 + [4 / 13])
DEALER_SCORES = np.arange(17, 22)  # the totals the dealer can stand on; index 0 of a distribution is "bust"
for _constant in (CARD_VALUES, CARD_PROBS, DEALER_SCORES):
    _constant.setflags(write=False)

N_STATES = _SIZES[0] * _SIZES[1] * _SIZES[2]  # 704
_STRIDES = (_SIZES[1] * _SIZES[2], _SIZES[2])  # row-major: (22, 2)

Transition = tuple[float, int, float, bool]
Model = dict[int, dict[int, list[Transition]]]


def state_index(player_sum: int, dealer_card: int, usable_ace: int) -> int:
    """The state index of an observation: ``player_sum * 22 + dealer_card * 2 + usable_ace``.

    Row-major over (sum, card, ace), the numbering of a Tuple of Discrete spaces; the inputs must lie in the space.
    """
    if not (0 <= player_sum < _SIZES[0] and 0 <= dealer_card < _SIZES[1] and 0 <= usable_ace < _SIZES[2]):
        raise ValueError(f"observation {(player_sum, dealer_card, usable_ace)} is outside {OBSERVATION_SPACE}")
    return player_sum * _STRIDES[0] + dealer_card * _STRIDES[1] + usable_ace


def state_indices(player_sums: Any, dealer_cards: Any, usable_aces: Any) -> np.ndarray:
    """The state indices (int64) of many observations at once, as :func:`state_index` numbers each one.

    The three arguments are integer arrays (or lists) of one shape, or shapes that broadcast together: e.g. the
    three arrays of a batch of observations from a VecEnv. ValueError for non-integers or values outside the space.

    :param player_sums: player sums, 0-31
    :param dealer_cards: dealer's showing cards, 0-10
    :param usable_aces: usable-ace flags, 0 or 1
    """
    parts = []
    given = {"player_sums": player_sums, "dealer_cards": dealer_cards, "usable_aces": usable_aces}
    for (name, values), size in zip(given.items(), _SIZES, strict=True):
        array = np.asarray(values)
        if array.size == 0:  # np.asarray([]) is float64
            array = array.astype(np.int64)
        if array.dtype.kind not in "iu":
            raise ValueError(f"{name} must hold integers, got an array of {array.dtype}")
        array = array.astype(np.int64, copy=False)
        if array.size and (array.min() < 0 or array.max() >= size):
            raise ValueError(f"{name} must lie in 0..{size - 1}, got values from {array.min()} to {array.max()}")
        parts.append(array)
    return parts[0] * _STRIDES[0] + parts[1] * _STRIDES[1] + parts[2]


def observation_of(state: int) -> tuple[int, int, int]:
    """The observation ``(player sum, dealer card, usable ace)`` of a state index."""
    if not 0 <= state < N_STATES:
        raise ValueError(f"state index {state!r} is outside 0..{N_STATES - 1}")
    player_sum, rest = divmod(int(state), _STRIDES[0])
    dealer_card, usable_ace = divmod(rest, _STRIDES[1])
    return player_sum, dealer_card, usable_ace


def _is_decision(player_sum: int, dealer_card: int, usable_ace: int) -> bool:
    """Whether the agent can face this observation: hard 4-21, soft 12-21, dealer showing 1-10."""
    lowest = 12 if usable_ace else 4
    return 1 <= dealer_card <= 10 and lowest <= player_sum <= 21


def reachable_states() -> list[tuple[int, int, int]]:
    """Every observation the agent can face in play (280), in state-index order.

    Hard totals 4-21 without a usable ace (4 = 2+2 ... 21 = 10+9+2), soft totals 12-21 with one (12 = A+A,
    13-21 = A+2 ... A+10), against a dealer showing 1 (ace) to 10.
    """
    return [
        (total, card, ace)
        for total in range(4, 22)
        for card in range(1, 11)
        for ace in (0, 1)
        if _is_decision(total, card, ace)
    ]


@cache
def _dealer_final(raw: int, has_ace: bool) -> np.ndarray:
    """Distribution of the dealer's result from a hand of ``raw`` points: [bust, 17, 18, 19, 20, 21]."""
    total = raw + 10 if has_ace and raw + 10 <= 21 else raw
    out = np.zeros(1 + DEALER_SCORES.size)
    if total >= 17:
        out[0 if total > 21 else total - 16] = 1.0
    else:
        for card, p in zip(CARD_VALUES.tolist(), CARD_PROBS.tolist(), strict=True):
            out += p * _dealer_final(raw + card, has_ace or card == 1)
    out.setflags(write=False)
    return out


@cache
def dealer_distribution(dealer_card: int) -> np.ndarray:
    """Distribution of the dealer's result when showing ``dealer_card``: [bust, 17, 18, 19, 20, 21].

    The hidden card is drawn from the infinite deck; the result is memoised (read-only array).
    """
    if not 1 <= dealer_card <= 10:
        raise ValueError(f"the dealer's showing card must be 1 (ace) to 10, got {dealer_card!r}")
    out = np.zeros(1 + DEALER_SCORES.size)
    for hidden, p in zip(CARD_VALUES.tolist(), CARD_PROBS.tolist(), strict=True):
        out += p * _dealer_final(dealer_card + hidden, dealer_card == 1 or hidden == 1)
    out.setflags(write=False)
    return out


def _stick_outcomes(player_sum: int, dealer_card: int) -> list[tuple[float, float]]:
    """(probability, reward) of sticking on ``player_sum``, one entry per reward with positive probability."""
    dist = dealer_distribution(dealer_card)
    scores = dist[1:]
    win = dist[0] + scores[DEALER_SCORES < player_sum].sum()
    draw = scores[DEALER_SCORES == player_sum].sum()
    lose = scores[DEALER_SCORES > player_sum].sum()
    return [(float(p), r) for p, r in ((lose, -1.0), (draw, 0.0), (win, 1.0)) if p > 0]


def _after_hit(player_sum: int, usable_ace: int, card: int) -> tuple[int, int]:
    """The observation's (sum, usable ace) after drawing ``card``; an ace counts 11 when that does not bust."""
    raw = player_sum - 10 * usable_ace + card
    has_ace = bool(usable_ace) or card == 1
    if has_ace and raw + 10 <= 21:
        return raw + 10, 1
    return raw, 0


@cache
def _model() -> tuple[tuple[tuple[Transition, ...], tuple[Transition, ...]], ...]:
    """The model as nested tuples (immutable, so it can be cached and shared)."""
    rows: list[tuple[tuple[Transition, ...], tuple[Transition, ...]]] = []
    for s in range(N_STATES):
        player_sum, dealer_card, usable_ace = observation_of(s)
        if not _is_decision(player_sum, dealer_card, usable_ace):
            rows.append((((1.0, s, 0.0, True),), ((1.0, s, 0.0, True),)))
            continue
        stick = tuple((p, s, r, True) for p, r in _stick_outcomes(player_sum, dealer_card))
        hit: list[Transition] = []
        for card, p in zip(CARD_VALUES.tolist(), CARD_PROBS.tolist(), strict=True):
            new_sum, new_ace = _after_hit(player_sum, usable_ace, card)
            bust = new_sum > 21
            hit.append((p, state_index(new_sum, dealer_card, new_ace), -1.0 if bust else 0.0, bust))
        rows.append((stick, tuple(hit)))
    return tuple(rows)


def blackjack_model() -> Model:
    """The toy-text model ``P[s][a] = [(prob, next_state, reward, terminated), ...]`` of Blackjack-v1.

    Built once and cached; every call returns fresh lists, so a caller may modify its copy. Any solver of
    toy-text models takes it, e.g. ``sb3_mc.dp.value_iteration``.
    """
    return {s: {STICK: list(stick), HIT: list(hit)} for s, (stick, hit) in enumerate(_model())}


@cache
def _initial_distribution() -> np.ndarray:
    dist = np.zeros(N_STATES)
    for first, p1 in zip(CARD_VALUES.tolist(), CARD_PROBS.tolist(), strict=True):
        for second, p2 in zip(CARD_VALUES.tolist(), CARD_PROBS.tolist(), strict=True):
            raw = first + second
            usable = int((first == 1 or second == 1) and raw + 10 <= 21)
            for dealer_card, p3 in zip(CARD_VALUES.tolist(), CARD_PROBS.tolist(), strict=True):
                dist[state_index(raw + 10 * usable, dealer_card, usable)] += p1 * p2 * p3
    dist.setflags(write=False)
    return dist


def initial_distribution() -> np.ndarray:
    """Probability (704,) of each state right after Gymnasium's deal: two cards each from the infinite deck.

    The observation is the player's sum (an ace counted 11 when it fits) and the dealer's showing card; the
    dealer's hidden card does not show. Hard 21 never appears here, soft 12 is A+A.
    """
    return _initial_distribution().copy()


class Rules(NamedTuple):
    """Blackjack-v1's settings: `sab` (Sutton & Barto's natural rule) and `natural` (a natural's win pays 1.5)."""

    sab: bool = False
    natural: bool = False


def _dealer_natural(dealer_card: int) -> float:
    """Probability that the dealer's two cards are A+10 when showing `dealer_card`."""
    if dealer_card == 1:
        return float(CARD_PROBS[9])
    if dealer_card == 10:
        return float(CARD_PROBS[0])
    return 0.0


def natural_stick_value(dealer_card: int, rules: Rules) -> float:
    """Expected reward of sticking on a dealt natural (A+10) against `dealer_card`, under `rules`.

    sab: +1 unless the dealer also has a natural (then 0); otherwise 21 against the dealer's play: a draw if
    the dealer makes 21, else a win, paying 1.5 with `natural`.
    """
    if rules.sab:
        return 1.0 - _dealer_natural(dealer_card)
    dealer_21 = float(dealer_distribution(dealer_card)[-1])
    return (1.5 if rules.natural else 1.0) * (1.0 - dealer_21)


def start_value(values: np.ndarray, policy: np.ndarray | None = None, rules: Rules | None = None) -> float:
    """Expected value of a hand under Gymnasium's deal, given the values (704,) of all states.

    With `sab` or `natural` the dealt naturals pay by those rules: where `policy` (704 actions, needed then)
    sticks on a soft 21, a natural is worth `natural_stick_value`; where it hits, the hand goes on as any other.
    """
    values = np.asarray(values, dtype=np.float64)
    if values.shape != (N_STATES,):
        raise ValueError(f"values must have shape ({N_STATES},), got {values.shape}")
    dist = _initial_distribution()
    rules = rules or Rules()
    if rules == Rules():
        return float(dist @ values)
    if policy is None:
        raise ValueError("with sab=True or natural=True the value of the deal depends on the policy: pass it")
    policy = np.asarray(policy)
    adjusted = values.copy()
    for card in range(1, 11):
        s = state_index(21, card, 1)  # every soft 21 of the deal is a natural
        if policy[s] == STICK:
            adjusted[s] = natural_stick_value(card, rules)
    return float(dist @ adjusted)


def threshold_policy(stick_from: int) -> np.ndarray:
    """The policy (704,) that sticks on sums of ``stick_from`` or more and hits below (Figure 5.1 uses 20)."""
    sums = np.array([observation_of(s)[0] for s in range(N_STATES)])
    return np.where(sums >= stick_from, STICK, HIT).astype(np.int64)


def _book_action(player_sum: int, dealer_card: int, usable_ace: int) -> int:
    """Sutton & Barto's Figure 5.2 for sums 12-21; hit below 12 (not shown in the book)."""
    if player_sum < 12:
        return HIT
    if usable_ace:
        if player_sum >= 19:
            return STICK
        if player_sum == 18:
            return STICK if 2 <= dealer_card <= 8 else HIT
        return HIT
    if player_sum >= 17:
        return STICK
    if player_sum >= 13:
        return STICK if 2 <= dealer_card <= 6 else HIT
    return STICK if 4 <= dealer_card <= 6 else HIT


def _figure_5_2_policy() -> np.ndarray:
    policy = np.array([_book_action(*observation_of(s)) for s in range(N_STATES)], dtype=np.int64)
    policy.setflags(write=False)
    return policy


FIGURE_5_2_POLICY = _figure_5_2_policy()
"""Sutton & Barto's Figure 5.2 optimal policy over the 704 states (read-only int64, 0 = stick, 1 = hit).

Sums 12-21 follow the book. Usable ace: stick on 19-21; on 18 stick against 2-8 and hit against 9, 10 and
ace; hit on 12-17. No usable ace: stick on 17-21; on 13-16 stick against 2-6; on 12 stick against 4-6; hit
otherwise. The book does not show sums below 12, where hitting never risks a bust: they hit. The rules are
applied as written to the index states that cannot occur in play (sums above 21 stick, dealer card 0 counts
as "otherwise"); the model ends those at once whatever the action.
"""


@cache
def _figure_5_2_cells() -> np.ndarray:
    cells = np.array(
        [state_index(t, c, a) for t in range(12, 22) for c in range(1, 11) for a in (0, 1)], dtype=np.int64
    )
    cells.setflags(write=False)
    return cells


def figure_5_2_cells() -> np.ndarray:
    """The 200 state indices Figure 5.2 shows: sums 12-21 x dealer card 1-10 x usable ace 0/1."""
    return _figure_5_2_cells().copy()


def figure_5_2_agreement(policy: np.ndarray) -> float:
    """Share (0-1) of Figure 5.2's 200 cells where ``policy`` (704 actions, 0/1) takes the book's action."""
    policy = np.asarray(policy)
    if policy.shape != (N_STATES,):
        raise ValueError(f"policy must have shape ({N_STATES},) (one action per state), got {policy.shape}")
    cells = _figure_5_2_cells()
    return float(np.mean(policy[cells] == FIGURE_5_2_POLICY[cells]))
