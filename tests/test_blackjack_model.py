"""Tests of `sb3_mc.blackjack_model`, the exact model of Blackjack-v1 (infinite deck, natural=False, sab=False).

Exact figures found here (dynamic programming on the model, gamma = 1):

- optimal value of a hand from Gymnasium's deal: -0.0465560 (-0.0466 to four places);
- Figure 5.3's state (player 13 with a usable ace, dealer 2) under "stick only on 20 or 21": -0.2772042
  (the book's estimate, from 100 million episodes, is -0.27726: within its standard error of about 1e-4);
- the exact optimal policy takes the book's Figure 5.2 action in all 200 cells (agreement 1.0). The closest
  calls it gets right are all without a usable ace: 12 vs 4 (stick by 0.0025), 16 vs 10 (hit by 0.0065),
  13 vs 2 (stick by 0.015), 12 vs 6 and 12 vs 3 (0.017, 0.019);
- sticking on every sum below 12 instead (book policy otherwise) is worth -0.1347 a hand.

Note: Gymnasium 1.4 registers Blackjack-v1 with ``sab=True``; the real env these rules match is
``gym.make("Blackjack-v1", sab=False)``.
"""

from __future__ import annotations

from functools import cache

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.envs.toy_text.blackjack import draw_card
from stable_baselines3.common.vec_env import DummyVecEnv

from envs.blackjack_vec_env import BlackjackVecEnv
from sb3_mc import blackjack_model as bm
from sb3_mc import dp
from sb3_mc.common.tabular_spaces import StateIndexer

FIG_5_3_STATE = (13, 2, 1)
HARD, SOFT = 0, 1


# Blackjack-v1 rules (sab=False, natural=False), infinite deck: cards 1-9 with probability 1/13, 10 with 4/13.
CARD_P = {c: (4 / 13 if c == 10 else 1 / 13) for c in range(1, 11)}


def hand_total(raw: int, ace: bool) -> int:
    return raw + 10 if ace and raw + 10 <= 21 else raw


@cache
def dealer_outcomes(raw: int, ace: bool) -> tuple:
    """Distribution of the dealer's final score (0 = bust) from `raw` points: draws to 17, stands on soft 17."""
    total = hand_total(raw, ace)
    if total >= 17:
        return (((total if total <= 21 else 0), 1.0),)
    out: dict = {}
    for card, p in CARD_P.items():
        for score, q in dealer_outcomes(raw + card, ace or card == 1):
            out[score] = out.get(score, 0.0) + p * q
    return tuple(out.items())


def stick_value(player_total: int, dealer_card: int) -> float:
    value = 0.0
    for hidden, p in CARD_P.items():
        for score, q in dealer_outcomes(dealer_card + hidden, dealer_card == 1 or hidden == 1):
            value += p * q * ((player_total > score) - (player_total < score))
    return value


@cache
def optimal_value(raw: int, ace: bool, dealer_card: int) -> float:
    total = hand_total(raw, ace)
    return max(stick_value(total, dealer_card), hit_value(raw, ace, dealer_card))


def hit_value(raw: int, ace: bool, dealer_card: int) -> float:
    value = 0.0
    for card, p in CARD_P.items():
        new_raw, new_ace = raw + card, ace or card == 1
        value += p * (-1.0 if hand_total(new_raw, new_ace) > 21 else optimal_value(new_raw, new_ace, dealer_card))
    return value


@pytest.fixture(scope="module")
def optimum() -> dp.DPResult:
    return dp.policy_iteration(bm.blackjack_tabular_model())


def s(player_sum: int, dealer_card: int, usable_ace: int) -> int:
    return bm.state_index(player_sum, dealer_card, usable_ace)


def outcome_probs(P: dict, state: int, action: int) -> dict[tuple[int, float], float]:
    """(next state, reward) -> probability of the model's transitions."""
    probs: dict[tuple[int, float], float] = {}
    for prob, nxt, reward, _terminated in P[state][action]:
        probs[(nxt, reward)] = probs.get((nxt, reward), 0.0) + prob
    return probs


def assert_frequencies_match(observed: dict, probs: dict, n: int, sigmas: float = 4.5) -> None:
    assert set(observed) <= set(probs), f"outcomes {set(observed) - set(probs)} have probability 0 in the model"
    for key, p in probs.items():
        sigma = np.sqrt(n * p * (1 - p))
        assert abs(observed.get(key, 0) - n * p) <= sigmas * sigma + 1e-9, (key, observed.get(key, 0), n * p)


# ---------------------------------------------------------------------------------------- indexing
def test_state_index_is_the_state_indexers():
    indexer = StateIndexer(bm.OBSERVATION_SPACE)
    assert indexer.n_states == bm.N_STATES == 704
    for state in range(bm.N_STATES):
        obs = indexer.observation(state)
        assert bm.observation_of(state) == obs
        assert bm.state_index(*obs) == state == obs[0] * 22 + obs[1] * 2 + obs[2]
    assert bm.OBSERVATION_SPACE == gym.make("Blackjack-v1").observation_space
    with pytest.raises(ValueError):
        bm.state_index(32, 1, 0)
    with pytest.raises(ValueError):
        bm.observation_of(704)


def test_state_indices_number_a_batch_as_state_index_and_the_state_indexer_do():
    indexer = StateIndexer(bm.OBSERVATION_SPACE)
    observations = [indexer.observation(state) for state in range(bm.N_STATES)]
    sums, cards, aces = (np.array(part) for part in zip(*observations, strict=True))
    indices = bm.state_indices(sums, cards, aces)
    assert indices.dtype == np.int64
    np.testing.assert_array_equal(indices, np.arange(bm.N_STATES))
    np.testing.assert_array_equal(indices, indexer.index_batch((sums, cards, aces)))
    assert bm.state_indices([13], [2], [1]).tolist() == [bm.state_index(13, 2, 1)]
    assert bm.state_indices(np.arange(12, 22), 10, 0).tolist() == [bm.state_index(t, 10, 0) for t in range(12, 22)]
    assert bm.state_indices([], [], []).size == 0
    with pytest.raises(ValueError, match="player_sums must lie in 0..31"):
        bm.state_indices([32], [1], [0])
    with pytest.raises(ValueError, match="usable_aces must lie in 0..1"):
        bm.state_indices([13], [1], [-1])
    with pytest.raises(ValueError, match="dealer_cards must hold integers"):
        bm.state_indices([13], [1.0], [0])


def test_the_model_lives_in_envs_and_sb3_mc_gives_the_same_objects():
    import envs.blackjack_model as env_model

    for name in env_model.__all__:
        assert getattr(bm, name) is getattr(env_model, name), name
    assert set(env_model.__all__) < set(bm.__all__)


# ----------------------------------------------------------------------------------- the model
def test_model_is_a_valid_toy_text_model():
    P = bm.blackjack_model()
    assert sorted(P) == list(range(704))
    for state, actions in P.items():
        assert sorted(actions) == [bm.STICK, bm.HIT]
        for action, transitions in actions.items():
            assert sum(p for p, *_ in transitions) == pytest.approx(1.0, abs=1e-12), (state, action)
            for p, nxt, reward, terminated in transitions:
                assert p > 0 and 0 <= nxt < 704 and reward in (-1.0, 0.0, 1.0)
                assert terminated or reward == 0.0  # only the last step pays
    model = dp.tabular_model(P)  # dp's own validation
    assert model.n_states == 704 and model.n_actions == 2


def test_stick_ends_in_the_same_observation_and_hit_busts_into_sums_above_21():
    P = bm.blackjack_model()
    for obs in bm.reachable_states():
        state = s(*obs)
        assert all(terminated and nxt == state for _, nxt, _, terminated in P[state][bm.STICK])
        for _p, nxt, reward, terminated in P[state][bm.HIT]:
            total, card, ace = bm.observation_of(nxt)
            assert card == obs[1]
            assert terminated == (total > 21) == (reward == -1.0)
            if terminated:
                assert ace == 0 and total <= 31


def test_hit_follows_the_ace_rule():
    P = bm.blackjack_model()

    def after_hit(obs):
        return {bm.observation_of(nxt): p for p, nxt, _, _ in P[s(*obs)][bm.HIT]}

    hard_11 = after_hit((11, 6, HARD))
    assert hard_11[(12, 6, HARD)] == pytest.approx(1 / 13)  # an ace on 11 counts 1: 11 would bust
    assert hard_11[(21, 6, HARD)] == pytest.approx(4 / 13)
    hard_10 = after_hit((10, 6, HARD))
    assert hard_10[(21, 6, SOFT)] == pytest.approx(1 / 13)  # here it counts 11
    soft_16 = after_hit((16, 6, SOFT))
    assert soft_16[(17, 6, SOFT)] == pytest.approx(1 / 13)
    assert soft_16[(21, 6, SOFT)] == pytest.approx(1 / 13)
    assert soft_16[(16, 6, HARD)] == pytest.approx(4 / 13)  # a 10 turns the ace into 1: never a bust
    assert all(total <= 21 for total, _, _ in soft_16)
    hard_21 = after_hit((21, 6, HARD))
    assert sorted(hard_21) == [(21 + c, 6, HARD) for c in range(1, 11)]


def test_states_that_cannot_occur_end_at_once_with_reward_0():
    P = bm.blackjack_model()
    reachable = {s(*obs) for obs in bm.reachable_states()}
    examples = [s(3, 5, HARD), s(0, 0, HARD), s(20, 0, HARD), s(11, 5, SOFT), s(22, 5, HARD), s(31, 10, HARD)]
    assert not reachable & set(examples)
    for state in set(range(704)) - reachable:
        for action in (bm.STICK, bm.HIT):
            assert P[state][action] == [(1.0, state, 0.0, True)]


def test_model_is_cached_and_handed_out_as_copies():
    P = bm.blackjack_model()
    P[s(20, 10, HARD)][bm.STICK].clear()
    P[0] = {}
    fresh = bm.blackjack_model()
    assert fresh[0] == {0: [(1.0, 0, 0.0, True)], 1: [(1.0, 0, 0.0, True)]}
    assert sum(p for p, *_ in fresh[s(20, 10, HARD)][bm.STICK]) == pytest.approx(1.0)
    assert bm.blackjack_tabular_model() is bm.blackjack_tabular_model()


def test_model_agrees_with_the_recursion_in_test_mc_control(optimum):
    # test_mc_control.py computes the same game by a direct recursion over (raw total, ace) hands
    for card in range(1, 11):
        dist = bm.dealer_distribution(card)
        reference = dict.fromkeys(range(0, 22), 0.0)
        for hidden, p in zip(range(1, 11), bm.CARD_PROBS, strict=True):
            for score, q in dealer_outcomes(card + hidden, card == 1 or hidden == 1):
                reference[score] += p * q
        assert dist == pytest.approx([reference[score] for score in (0, 17, 18, 19, 20, 21)], abs=1e-12)
    for total, card, ace in bm.reachable_states():
        state, raw = s(total, card, ace), total - 10 * ace
        assert optimum.Q[state, bm.STICK] == pytest.approx(stick_value(total, card), abs=1e-12)
        assert optimum.Q[state, bm.HIT] == pytest.approx(hit_value(raw, bool(ace), card), abs=1e-12)
        assert optimum.V[state] == pytest.approx(optimal_value(raw, bool(ace), card), abs=1e-12)


# ------------------------------------------------------------------------ states and the deal
def test_reachable_states_are_those_reachable_from_the_deal():
    states = bm.reachable_states()
    assert len(states) == len(set(states)) == 280
    assert states == sorted(states)  # index order
    assert {(t, a) for t, _, a in states} == {(t, HARD) for t in range(4, 22)} | {(t, SOFT) for t in range(12, 22)}
    P = bm.blackjack_model()
    seen = set(np.flatnonzero(bm.initial_distribution() > 0).tolist())
    frontier = list(seen)
    while frontier:
        state = frontier.pop()
        for action in (bm.STICK, bm.HIT):
            for p, nxt, _, terminated in P[state][action]:
                if p > 0 and not terminated and nxt not in seen:
                    seen.add(nxt)
                    frontier.append(nxt)
    assert {bm.observation_of(state) for state in seen} == set(states)


def test_initial_distribution():
    dist = bm.initial_distribution()
    assert dist.shape == (704,) and dist.sum() == pytest.approx(1.0)
    support = {bm.observation_of(state) for state in np.flatnonzero(dist)}
    assert support == set(bm.reachable_states()) - {(21, c, HARD) for c in range(1, 11)}  # 270: no hard 21
    p, ten = 1 / 13, 4 / 13
    assert dist[s(12, 10, SOFT)] == pytest.approx(p * p * ten)  # A+A
    assert dist[s(21, 1, SOFT)] == pytest.approx(2 * p * ten * p)  # A+10, dealer shows an ace
    assert dist[s(20, 7, HARD)] == pytest.approx(ten * ten * p)  # 10+10
    assert dist[s(12, 3, HARD)] == pytest.approx((2 * ten * p + 7 * p * p) * p)  # 10+2, 2+10, 3+9 ... 9+3
    dist[0] = 1.0  # a copy
    assert bm.initial_distribution()[0] == 0.0


def test_initial_distribution_matches_the_real_deal():
    env = gym.make("Blackjack-v1", sab=False).unwrapped
    env.reset(seed=1)
    n = 20_000
    observed: dict = {}
    for _ in range(n):
        total, card, ace = env.reset()[0]
        observed[(total, ace)] = observed.get((total, ace), 0) + 1
        observed[card] = observed.get(card, 0) + 1
    dist = bm.initial_distribution()
    probs: dict = {}
    for state in np.flatnonzero(dist):
        total, card, ace = bm.observation_of(state)
        probs[(total, ace)] = probs.get((total, ace), 0.0) + dist[state]
        probs[card] = probs.get(card, 0.0) + dist[state]
    assert_frequencies_match(observed, probs, n)


# ----------------------------------------------------------------------------- exact values
def test_optimal_value_from_the_deal(optimum):
    vi = dp.value_iteration(bm.blackjack_model())
    np.testing.assert_allclose(vi.V, optimum.V, atol=1e-10)
    assert np.array_equal(vi.policy, optimum.policy)
    assert bm.start_value(optimum.V) == pytest.approx(-0.0465560, abs=1e-7)
    assert bm.start_value(optimum.V) == pytest.approx(-0.0466, abs=1e-4)  # the figure to four places
    with pytest.raises(ValueError):
        bm.start_value(np.zeros(280))


def test_figure_5_3_state_value():
    target = bm.threshold_policy(20)  # stick only on 20 or 21
    assert target[s(19, 5, SOFT)] == bm.HIT and target[s(20, 5, HARD)] == bm.STICK
    value = dp.policy_evaluation(bm.blackjack_model(), target)[s(*FIG_5_3_STATE)]
    assert value == pytest.approx(-0.2772042, abs=1e-7)
    assert value == pytest.approx(-0.27726, abs=1e-4)  # the book's 100-million-episode estimate


def test_exact_optimum_is_figure_5_2(optimum):
    cells = bm.figure_5_2_cells()
    assert cells.size == 200 and len(set(cells.tolist())) == 200
    assert {bm.observation_of(c)[0] for c in cells} == set(range(12, 22))
    assert bm.figure_5_2_agreement(optimum.policy) == 1.0
    # every exact decision in the figure's range is clear of a tie; the closest ones, without a usable ace:
    gaps = {bm.observation_of(c): optimum.Q[c, optimum.policy[c]] - optimum.Q[c, 1 - optimum.policy[c]] for c in cells}
    closest = sorted(gaps, key=gaps.get)[:5]
    assert closest == [(12, 4, HARD), (16, 10, HARD), (13, 2, HARD), (12, 6, HARD), (12, 3, HARD)]
    assert gaps[(12, 4, HARD)] == pytest.approx(0.00247, abs=1e-5)
    assert gaps[(16, 10, HARD)] == pytest.approx(0.00647, abs=1e-5)
    # below 12 the optimum always hits, as FIGURE_5_2_POLICY does, so the book's policy is optimal
    below = [s(*obs) for obs in bm.reachable_states() if obs[0] < 12]
    assert np.all(optimum.policy[below] == bm.HIT) and np.all(bm.FIGURE_5_2_POLICY[below] == bm.HIT)
    book_value = bm.start_value(dp.policy_evaluation(bm.blackjack_model(), bm.FIGURE_5_2_POLICY))
    assert book_value == pytest.approx(bm.start_value(optimum.V), abs=1e-12)


def test_figure_5_2_policy_and_agreement():
    book = bm.FIGURE_5_2_POLICY
    assert book.shape == (704,) and not book.flags.writeable
    assert book[s(18, 8, SOFT)] == bm.STICK and book[s(18, 9, SOFT)] == bm.HIT and book[s(18, 1, SOFT)] == bm.HIT
    assert book[s(17, 2, SOFT)] == bm.HIT and book[s(19, 10, SOFT)] == bm.STICK
    assert book[s(16, 6, HARD)] == bm.STICK and book[s(16, 7, HARD)] == bm.HIT and book[s(13, 1, HARD)] == bm.HIT
    assert book[s(12, 3, HARD)] == bm.HIT and book[s(12, 4, HARD)] == bm.STICK and book[s(17, 10, HARD)] == bm.STICK
    assert book[s(11, 6, HARD)] == bm.HIT
    assert int(np.sum(book[bm.figure_5_2_cells()] == bm.STICK)) == 3 * 10 + 7 + 5 * 10 + 4 * 5 + 3
    assert bm.figure_5_2_agreement(book) == 1.0
    assert bm.figure_5_2_agreement(1 - book) == 0.0
    one_off = book.copy()
    one_off[s(12, 4, HARD)] = bm.HIT
    one_off[s(5, 4, HARD)] = bm.STICK  # outside the figure: not counted
    assert bm.figure_5_2_agreement(one_off) == pytest.approx(199 / 200)
    with pytest.raises(ValueError):
        bm.figure_5_2_agreement(book[:200])


def test_sticking_below_12_costs_about_a_tenth_of_a_bet():
    sums = np.array([bm.observation_of(state)[0] for state in range(704)])
    policy = np.where(sums < 12, bm.STICK, bm.FIGURE_5_2_POLICY)
    assert bm.start_value(dp.policy_evaluation(bm.blackjack_model(), policy)) == pytest.approx(-0.1347, abs=1e-4)


# ------------------------------------------------------------------------------ the real env
STICK_HANDS = [([10, 6], 10), ([1, 7], 1), ([10, 10], 6), ([10, 2], 4)]
HIT_HANDS = [([5, 6], 6), ([1, 5], 10), ([10, 6], 10), ([1, 10, 1], 7)]  # the last: hard 12 holding an ace


@pytest.mark.parametrize(("action", "hand", "card"), [(0, *h) for h in STICK_HANDS] + [(1, *h) for h in HIT_HANDS])
def test_model_matches_the_real_env(action, hand, card):
    env = gym.make("Blackjack-v1", sab=False).unwrapped
    env.reset(seed=10 * sum(hand) + card + action)
    n = 4_000
    observed: dict = {}
    for _ in range(n):
        env.player = list(hand)
        env.dealer = [card, draw_card(env.np_random)]
        obs, reward, *_ = env.step(action)
        key = (bm.state_index(*obs), float(reward))
        observed[key] = observed.get(key, 0) + 1
    start = (sum(hand) + 10, card, 1) if 1 in hand and sum(hand) <= 11 else (sum(hand), card, 0)
    assert_frequencies_match(observed, outcome_probs(bm.blackjack_model(), s(*start), action), n)


# ------------------------------------------------------------------------------------- rules
def test_rules_of_reads_the_settings():
    assert bm.rules_of(gym.make("Blackjack-v1")) == bm.Rules(sab=True)  # Gymnasium registers it with sab=True
    assert bm.rules_of(gym.make("Blackjack-v1", sab=False)) == bm.Rules()
    assert bm.rules_of(gym.make("Blackjack-v1", sab=False, natural=True)) == bm.Rules(natural=True)
    assert bm.rules_of(DummyVecEnv([lambda: gym.make("Blackjack-v1", sab=False)])) == bm.Rules()
    assert bm.rules_of(BlackjackVecEnv(2)) == bm.Rules(sab=True)
    assert bm.rules_of(BlackjackVecEnv(2, sab=False, natural=True)) == bm.Rules(natural=True)
    with pytest.raises(ValueError, match="not a Blackjack env"):
        bm.rules_of(gym.make("FrozenLake-v1"))


def test_start_values_under_every_rule_set():
    # The rules change only what a dealt natural earns by sticking; the optimal policy is the same.
    optimum = dp.policy_iteration(bm.blackjack_tabular_model())
    assert bm.policy_start_value(optimum.policy) == pytest.approx(-0.0465560, abs=1e-7)  # sab=False
    sab = bm.policy_start_value(optimum.policy, bm.Rules(sab=True))  # gym.make("Blackjack-v1")
    assert sab == pytest.approx(-0.0431131, abs=1e-7)
    assert bm.policy_start_value(optimum.policy, bm.Rules(natural=True)) == pytest.approx(-0.0257292, abs=1e-7)
    # by hand: a natural (probability 2 * 1/13 * 4/13) against an ace or a ten sometimes meets the dealer's natural
    p_natural = 2 * (1 / 13) * (4 / 13)
    assert bm.natural_stick_value(1, bm.Rules(sab=True)) == pytest.approx(1 - 4 / 13)
    assert bm.natural_stick_value(10, bm.Rules(sab=True)) == pytest.approx(1 - 1 / 13)
    assert bm.natural_stick_value(5, bm.Rules(sab=True)) == 1.0
    gain = sum(
        (1 / 13 if c < 10 else 4 / 13)
        * (bm.natural_stick_value(c, bm.Rules(sab=True)) - bm.natural_stick_value(c, bm.Rules()))
        for c in range(1, 11)
    )
    assert sab - bm.policy_start_value(optimum.policy) == pytest.approx(p_natural * gain, abs=1e-12)
    with pytest.raises(ValueError, match="depends on the policy"):
        bm.start_value(optimum.V, rules=bm.Rules(sab=True))


@pytest.mark.parametrize("sab, natural", [(True, False), (False, False), (False, True)])
def test_dealt_naturals_pay_as_the_real_env_and_the_model_say(sab, natural):
    # The real env's own rules, on a natural (A+10) dealt by hand against a chosen dealer card.
    from gymnasium.envs.toy_text.blackjack import draw_card

    rules = bm.Rules(sab=sab, natural=natural)
    env = gym.make("Blackjack-v1", sab=sab, natural=natural)
    env.reset(seed=11)
    base = env.unwrapped
    for card in (1, 6, 10):  # 1,500 hands a card: 4.5 standard errors are below 0.04, the rules differ by 0.1 or more
        rewards = []
        for _ in range(1500):
            env.reset()
            base.player, base.dealer = [1, 10], [card, draw_card(base.np_random)]
            rewards.append(env.step(bm.STICK)[1])
        got = np.array(rewards)
        sigma = max(got.std(), 0.05) / np.sqrt(got.size)
        assert abs(got.mean() - bm.natural_stick_value(card, rules)) < 4.5 * sigma, (card, got.mean())
