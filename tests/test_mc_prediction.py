"""Tests of `MonteCarloPrediction`: V of a given policy from the returns it earns (Sutton & Barto 5.1).

Ground truth comes from exact dynamic programming (`sb3_mc.dp`). The 4x3 world (Russell & Norvig, Artificial
Intelligence: A Modern Approach, 3rd ed., Figure 17.1):

    0  1  2  3(+1)
    4  #  6  7(-1)
    8  9 10 11          start = 8, obstacle = 5

Statistical budgets: under the optimal policy the returns after cells 6 and 11 spread the most (standard
deviation 0.64 and 0.59 at gamma 1, from DP), the others about 0.25. With exploring starts, cell 11 is only
ever reached as a start, so it gets the fewest returns; every budget below is sized from that cell.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from prediction_helpers import assert_same_estimates
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import DummyVecEnv

import envs
from sb3_mc import MonteCarloControl, MonteCarloPrediction
from sb3_mc.dp import policy_evaluation

UP, RIGHT, DOWN, LEFT = 0, 1, 2, 3
START = 8
FREE_STATES = [0, 1, 2, 4, 6, 8, 9, 10, 11]
NEVER_ACTED_IN = [3, 5, 7]  # terminals and the obstacle: no action is ever taken there
RANDOM_POLICY_START_VALUE = -1.547  # the equiprobable policy from the start at gamma 1 (policy evaluation: -1.5473)
STICK, HIT = 0, 1
BLACKJACK_SHAPE = (32, 11, 2)  # Tuple(Discrete(32), Discrete(11), Discrete(2)), indexed row-major


def dp_values(policy: np.ndarray, gamma: float = 1.0) -> np.ndarray:
    return policy_evaluation(envs.GridWorldEnv(), policy, gamma=gamma)


def max_error(model: MonteCarloPrediction, expected: np.ndarray) -> float:
    return float(np.max(np.abs(model.values[FREE_STATES] - expected[FREE_STATES])))


def seeded(model: MonteCarloPrediction, seed: int) -> MonteCarloPrediction:
    """Seed the env explicitly: `seed=` alone does not reach a Gymnasium env yet (see the seed test below)."""
    model.set_random_seed(seed)
    return model


def deterministic_world_vec_env(n_envs: int = 1, **kwargs) -> envs.GridWorldVecEnv:
    """The 4x3 layout with noise-free moves: returns can be computed by hand."""
    return envs.GridWorldVecEnv(n_envs, seed=0, transition=np.eye(4), **kwargs)


# 8 -> 4 -> 0 -> 1 -> 2 -> (3, +1): five steps, four of them paying -0.04.
TOP_PATH = np.zeros(12, dtype=np.int64)
TOP_PATH[[8, 4]] = UP
TOP_PATH[[0, 1, 2]] = RIGHT
TOP_PATH_STATES = [8, 4, 0, 1, 2]


def top_path_returns(gamma: float) -> dict[int, float]:
    returns, g = {}, 1.0
    for state in reversed(TOP_PATH_STATES):
        returns[state] = g
        g = -0.04 + gamma * g
    return returns


class StepCounter(BaseCallback):
    """Counts `on_step` calls, checks the locals SB3 callbacks read, and stops after `stop_after` calls."""

    def __init__(self, stop_after: int | None = None) -> None:
        super().__init__()
        self.stop_after = stop_after
        self.calls = 0
        self.timesteps: list[int] = []
        self.started = self.ended = 0

    def _on_training_start(self) -> None:
        self.started += 1

    def _on_training_end(self) -> None:
        self.ended += 1

    def _on_step(self) -> bool:
        self.calls += 1
        self.timesteps.append(self.num_timesteps)
        for key in ("dones", "new_obs", "infos", "rewards"):
            assert key in self.locals, key
        assert len(self.locals["dones"]) == self.training_env.num_envs
        return self.stop_after is None or self.calls < self.stop_after


# ------------------------------------------------------------------------------------- reproducibility
def test_seed_makes_runs_on_a_gym_env_reproducible(optimal_policy):
    # SB3 algorithms call `set_random_seed(self.seed)` in `_setup_model`, which seeds the env at its next reset;
    # two models built with the same seed on the same env id must then see the same episodes.
    runs = []
    for _ in range(2):
        model = MonteCarloPrediction(optimal_policy, "GridWorld4x3-v0", exploring_starts=True, seed=3)
        runs.append(model.learn(3_000))
    assert_same_estimates(*runs)


def test_explicit_set_random_seed_makes_runs_reproducible(optimal_policy):
    runs = []
    for _ in range(2):
        model = MonteCarloPrediction(optimal_policy, "GridWorld4x3-v0", exploring_starts=True, seed=3)
        runs.append(seeded(model, 3).learn(3_000))
    assert_same_estimates(*runs)


# ---------------------------------------------------------------------------- convergence to DP values
@pytest.mark.parametrize("first_visit", [True, False])
def test_exploring_starts_vec_env_matches_dp_in_every_free_cell(optimal_policy, first_visit):
    # 600k steps: ~12k returns at cell 11, standard error 0.0053 there (0.02 is ~3.8 of them), 0.004 at cell 6.
    model = MonteCarloPrediction(
        optimal_policy,
        envs.GridWorldVecEnv(64, exploring_starts=True, seed=11),
        first_visit=first_visit,
        seed=11,
    )
    model.learn(600_000)
    assert np.all(model.visit_counts[FREE_STATES] > 10_000)
    assert max_error(model, dp_values(optimal_policy)) < 0.02


def test_exploring_starts_env_id_matches_dp_in_every_free_cell(optimal_policy):
    # A single Gymnasium env takes ~40 us a step, so the budget is smaller than on the vec env: 220k steps give
    # ~4.6k first visits of cell 11 (standard error 0.0087) and ~9.6k of cell 6 (0.0065). (Every-visit
    # averages are checked against DP on the vec env above.)
    model = MonteCarloPrediction(optimal_policy, "GridWorld4x3-v0", exploring_starts=True, seed=3)
    seeded(model, 3).learn(220_000)
    assert model.env.get_attr("exploring_starts") == [False]  # random starts only inside learn: ...
    assert np.all(model.visit_counts[FREE_STATES] > 4_000)  # ... where they reached every free cell
    assert max_error(model, dp_values(optimal_policy)) < 0.02


def test_every_visit_counts_at_least_first_visit_counts_on_the_same_data(optimal_policy):
    # The policy is a fixed array and both models seed the env with the same seed: the same episodes.
    first, every = (
        seeded(
            MonteCarloPrediction(
                optimal_policy, "GridWorld4x3-v0", exploring_starts=True, first_visit=first_visit, seed=3
            ),
            3,
        ).learn(20_000)
        for first_visit in (True, False)
    )
    assert first.num_timesteps == every.num_timesteps == 20_000
    assert first._episode_num == every._episode_num  # the same episodes
    assert np.all(every.visit_counts >= first.visit_counts)
    # Cells 6, 8, 9 and 4 are revisited whenever a move bumps into a wall or the obstacle.
    assert np.all(every.visit_counts[[4, 6, 8, 9]] > first.visit_counts[[4, 6, 8, 9]])
    # Every step of a finished episode is one visit; only the episode still running at the end is left out.
    unfinished = every.num_timesteps - int(every.visit_counts.sum())
    assert 0 <= unfinished < 200


def test_without_exploring_starts_the_bottom_right_cells_get_no_estimate(optimal_policy):
    model = seeded(MonteCarloPrediction(optimal_policy, "GridWorld4x3-v0", seed=0), 0)
    model.learn(10_000)
    counts, values = model.visit_counts, model.values
    assert counts[10] == 0 and counts[11] == 0
    assert np.isnan(values[10]) and np.isnan(values[11])
    reached = [0, 1, 2, 4, 6, 8, 9]
    assert np.all(counts[reached] > 0)
    assert np.all(np.isfinite(values[reached]))
    assert np.all(counts[NEVER_ACTED_IN] == 0) and np.all(np.isnan(values[NEVER_ACTED_IN]))
    # ~1500 episodes start at 8 (standard error 0.0065 there).
    assert values[START] == pytest.approx(dp_values(optimal_policy)[START], abs=0.03)
    # `values` is a copy: writing to it does not touch the model.
    values[:] = 0.0
    assert np.isnan(model.values[10])


def test_exploring_starts_flag_on_an_env_with_a_fixed_start_warns(optimal_policy):
    model = MonteCarloPrediction(optimal_policy, envs.GridWorldEnv(), exploring_starts=True, seed=0)
    with pytest.warns(UserWarning, match="always starts in the same state"):
        model.learn(10)


# ------------------------------------------------------------------------- exact returns, hand-computed
@pytest.mark.parametrize("gamma", [1.0, 0.9])
def test_deterministic_path_values_are_exact_returns(gamma):
    model = MonteCarloPrediction(TOP_PATH, deterministic_world_vec_env(), gamma=gamma, seed=0)
    model.learn(50)  # exactly ten episodes of five steps
    expected = top_path_returns(gamma)
    for state, g in expected.items():
        assert model.visit_counts[state] == 10
        assert model.values[state] == pytest.approx(g, abs=1e-6)
    others = [s for s in range(12) if s not in expected]
    assert np.all(model.visit_counts[others] == 0) and np.all(np.isnan(model.values[others]))
    np.testing.assert_allclose(
        model.values[TOP_PATH_STATES],
        policy_evaluation(envs.GridWorldEnv(transition=np.eye(4)), TOP_PATH, gamma=gamma)[TOP_PATH_STATES],
        atol=1e-6,
    )


def test_constant_alpha_on_exact_returns():
    alpha = 0.1
    model = MonteCarloPrediction(TOP_PATH, deterministic_world_vec_env(), alpha=alpha, seed=0)
    model.learn(50)
    # Ten equal returns G from V = 0: V = (1 - (1 - alpha)**10) G, however the returns are batched.
    for state, g in top_path_returns(1.0).items():
        assert model.values[state] == pytest.approx((1.0 - (1.0 - alpha) ** 10) * g, abs=1e-6)


@pytest.mark.parametrize(("first_visit", "count", "value"), [(True, 10, -0.2), (False, 50, -0.12)])
def test_first_and_every_visit_on_a_looping_episode(first_visit, count, value):
    # Always DOWN from 8 bumps into the bottom edge: five steps in 8, then the time limit of 5 cuts the episode.
    # Returns from the visits: -0.2, -0.16, -0.12, -0.08, -0.04. First visit keeps -0.2; every visit averages.
    policy = np.full(12, DOWN, dtype=np.int64)
    model = MonteCarloPrediction(
        policy, deterministic_world_vec_env(max_episode_steps=5), first_visit=first_visit, seed=0
    )
    model.learn(50)
    assert model.visit_counts[START] == count
    assert int(model.visit_counts.sum()) == count
    assert model.values[START] == pytest.approx(value, abs=1e-6)


def test_truncated_episodes_are_ignored_when_asked():
    policy = np.full(12, DOWN, dtype=np.int64)
    model = MonteCarloPrediction(
        policy, deterministic_world_vec_env(max_episode_steps=5), learn_from_truncated=False, seed=0
    )
    model.learn(50)
    assert int(model.visit_counts.sum()) == 0
    assert np.all(np.isnan(model.values))


# ------------------------------------------------------------------------------ stochastic dynamics
def test_constant_alpha_tracks_dp_values(optimal_policy):
    # alpha = 0.0005 is worth ~4000 returns: standard error <= 0.64 / sqrt(4000) = 0.01 in every cell, and
    # every cell sees > 12k returns, so the start from V = 0 is forgotten ((1 - alpha)**12_000 ~ 2.5e-3).
    model = MonteCarloPrediction(
        optimal_policy, envs.GridWorldVecEnv(64, exploring_starts=True, seed=5), alpha=0.0005, seed=5
    )
    model.learn(600_000)
    assert np.all(model.visit_counts[FREE_STATES] > 11_000)
    assert max_error(model, dp_values(optimal_policy)) < 0.05


def test_gamma_0_9_matches_policy_evaluation_at_0_9(optimal_policy):
    model = MonteCarloPrediction(
        optimal_policy, envs.GridWorldVecEnv(64, exploring_starts=True, seed=6), gamma=0.9, seed=6
    )
    model.learn(400_000)
    expected = dp_values(optimal_policy, gamma=0.9)
    assert max_error(model, expected) < 0.02
    # Discounting matters here: the gamma 1 values are far off.
    assert max_error(model, dp_values(optimal_policy, gamma=1.0)) > 0.1


# ---------------------------------------------------------------------------------- policy inputs
def test_uniformly_random_callable_policy_from_the_start():
    rng = np.random.default_rng(0)
    seen: list[object] = []

    def random_policy(obs):
        if len(seen) < 5:
            seen.append(obs)
        return rng.integers(4)

    model = MonteCarloPrediction(random_policy, envs.GridWorldVecEnv(16, seed=1), seed=1)
    model.learn(100_000)
    # ~3000 episodes of ~32 steps from the start; the return's standard deviation there is 1.37 (DP), so the
    # standard error is 0.025.
    assert model.visit_counts[START] > 2_500
    assert model.values[START] == pytest.approx(RANDOM_POLICY_START_VALUE, abs=0.1)
    assert all(isinstance(obs, int) and 0 <= obs < 12 for obs in seen)  # one observation at a time


class ArrayPredictor:
    """A minimal SB3-like model: `predict` maps a batch of observations to actions of a fixed array."""

    def __init__(self, table: np.ndarray) -> None:
        self.table = np.asarray(table)
        self.deterministic_flags: set[bool] = set()

    def predict(self, observation, state=None, episode_start=None, deterministic=False):
        self.deterministic_flags.add(deterministic)
        return self.table[np.asarray(observation)], None


@pytest.mark.parametrize("deterministic", [True, False])
def test_object_with_predict_is_evaluated_like_its_array(optimal_policy, deterministic):
    predictor = ArrayPredictor(optimal_policy)
    by_model = MonteCarloPrediction(
        predictor, envs.GridWorldVecEnv(16, exploring_starts=True, seed=4), deterministic=deterministic, seed=4
    )
    by_array = MonteCarloPrediction(optimal_policy, envs.GridWorldVecEnv(16, exploring_starts=True, seed=4), seed=4)
    by_model.learn(20_000)
    by_array.learn(20_000)
    assert predictor.deterministic_flags == {deterministic}
    assert_same_estimates(by_model, by_array)
    assert by_model.predict(START)[0] == optimal_policy[START]


def test_trained_monte_carlo_control_is_evaluated_with_its_greedy_policy():
    control = MonteCarloControl(
        "TabularPolicy", envs.GridWorldVecEnv(16, exploring_starts=True, seed=0), exploring_starts=True, seed=0
    )
    control.learn(150_000)
    greedy = control.greedy_policy.copy()
    exact = dp_values(greedy)
    assert np.all(np.isfinite(exact[FREE_STATES]))  # a proper policy: its episodes end

    by_model = MonteCarloPrediction(control, envs.GridWorldVecEnv(16, exploring_starts=True, seed=9), seed=9)
    by_array = MonteCarloPrediction(greedy, envs.GridWorldVecEnv(16, exploring_starts=True, seed=9), seed=9)
    by_model.learn(30_000)
    by_array.learn(30_000)
    assert_same_estimates(by_model, by_array)
    assert np.all(by_model.visit_counts[FREE_STATES] > 0)


@pytest.mark.parametrize(
    "bad_policy",
    [
        np.zeros(5, dtype=np.int64),  # too few states
        np.zeros((12, 1), dtype=np.int64),  # wrong shape
        np.full(12, 4, dtype=np.int64),  # action 4 does not exist
        np.full(12, -1, dtype=np.int64),  # negative action
        [0] * 11,  # a list of the wrong length
        "UP",  # a string
        42,  # neither an array, a callable nor a model
    ],
    ids=["short", "2d", "too-large", "negative", "short-list", "string", "int"],
)
def test_bad_policy_inputs_raise_value_error(bad_policy):
    with pytest.raises(ValueError):
        MonteCarloPrediction(bad_policy, envs.GridWorldEnv())


def test_list_policy_is_accepted(optimal_policy):
    model = MonteCarloPrediction(optimal_policy.tolist(), deterministic_world_vec_env(), seed=0)
    model.learn(100)
    assert model.num_timesteps == 100


# ---------------------------------------------------------------------------------- learn semantics
@pytest.mark.parametrize(
    ("make_env", "total", "expected"),
    [
        (lambda: envs.GridWorldEnv(), 64, 64),
        (lambda: envs.GridWorldVecEnv(8, seed=0), 100, 104),
        (lambda: DummyVecEnv([lambda: gym.make("GridWorld4x3-v0")] * 4), 10, 12),
    ],
    ids=["one-env", "vec-8", "dummy-4"],
)
def test_exact_step_counts_and_one_callback_call_per_step(optimal_policy, make_env, total, expected):
    model = MonteCarloPrediction(optimal_policy, make_env(), seed=0)
    counter = StepCounter()
    model.learn(total, callback=counter)
    n_envs = model.n_envs
    assert model.num_timesteps == expected
    assert counter.calls == expected // n_envs
    assert counter.timesteps == [n_envs * (i + 1) for i in range(counter.calls)]
    assert counter.started == 1 and counter.ended == 1


@pytest.mark.parametrize("n_envs", [1, 8])
def test_callback_returning_false_stops_learning(optimal_policy, n_envs):
    model = MonteCarloPrediction(optimal_policy, envs.GridWorldVecEnv(n_envs, seed=0), seed=0)
    counter = StepCounter(stop_after=5)
    model.learn(10_000, callback=counter)
    assert counter.calls == 5
    assert model.num_timesteps == 5 * n_envs


def test_reset_num_timesteps_false_continues_where_learning_stopped(optimal_policy):
    def make_model():
        env = envs.GridWorldVecEnv(4, exploring_starts=True, seed=2)
        return MonteCarloPrediction(optimal_policy, env, seed=2)

    in_one_go = make_model().learn(2_000)
    in_two_parts = make_model().learn(1_000)
    in_two_parts.learn(1_000, reset_num_timesteps=False)
    assert in_two_parts.num_timesteps == in_one_go.num_timesteps == 2_000
    # The running episodes went on (no reset in between): the data are the same as in one go.
    np.testing.assert_array_equal(in_two_parts.visit_counts, in_one_go.visit_counts)
    np.testing.assert_allclose(in_two_parts.values, in_one_go.values, rtol=1e-12, atol=1e-12)

    restarted = make_model().learn(1_000)
    restarted.learn(1_000)
    assert restarted.num_timesteps == 1_000


@pytest.mark.parametrize(
    "make_env",
    [
        lambda: envs.GridWorldEnv(exploring_starts=True),
        lambda: DummyVecEnv([lambda: gym.make("GridWorld4x3-v0", exploring_starts=True)] * 4),
        lambda: envs.GridWorldVecEnv(4, exploring_starts=True, seed=0),
    ],
    ids=["one-env", "dummy-4", "grid-vec-4"],
)
def test_learns_with_every_kind_of_env(optimal_policy, make_env):
    model = seeded(MonteCarloPrediction(optimal_policy, make_env(), seed=8), 8)
    model.learn(20_000)
    # ~400 returns at cell 11: standard error 0.03, so 0.15 is a wide margin.
    assert np.all(model.visit_counts[FREE_STATES] > 200)
    assert max_error(model, dp_values(optimal_policy)) < 0.15


# -------------------------------------------------------------------------------------------- Blackjack
def test_blackjack_stick_on_20_or_21_matches_sutton_barto_figure_5_1():
    seen_types: set[type] = set()

    def stick_on_20(obs):
        seen_types.add(type(obs))
        player_sum, _dealer, _ace = obs
        return STICK if player_sum >= 20 else HIT

    model = seeded(MonteCarloPrediction(stick_on_20, "Blackjack-v1", exploring_starts=True, seed=0), 0)
    model.learn(10_000)  # ~5000 episodes, ~25 starts in each of the 200 states
    assert seen_types == {tuple}
    values = model.values.reshape(BLACKJACK_SHAPE)
    counts = model.visit_counts.reshape(BLACKJACK_SHAPE)
    # Exploring starts reach every player sum 12-21, dealer card 1-10 and usable ace.
    assert np.all(counts[12:22, 1:11, :] > 0)
    assert np.isnan(values[0, 0, 0]) and counts[0, 0, 0] == 0  # never an observation
    no_ace = values[:, 1:11, 0]
    # S&B Fig. 5.1 (no usable ace): ~0.65 at 20 (lower against an ace), ~0.9 at 21, ~-0.6 at 13.
    assert np.count_nonzero(no_ace[20] > 0) >= 8
    assert no_ace[20].mean() > 0.4
    assert no_ace[21].mean() > 0.75
    assert no_ace[13].mean() < -0.3
