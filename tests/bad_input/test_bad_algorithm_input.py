"""Bad input to the algorithms: every case raises a ValueError that names the argument, before anything changes.

Constructor arguments, `learn` and `predict` arguments, observations an env should not return, tables the
machine cannot hold, and NaN or infinite rewards from the env (refused where they enter, or skipped on request).
"""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

from envs import GridWorldVecEnv
from sb3_mc import MonteCarloControl, MonteCarloPrediction, OffPolicyMonteCarloControl
from sb3_mc.common.hyperparameters import HyperparameterError


def grid(n: int = 2) -> GridWorldVecEnv:
    return GridWorldVecEnv(n, seed=0)


class RewardEnv(gym.Env):
    """A walk 0 -> 1 -> 2 (end) with reward 1 a step, except a chosen (episode, step) that pays `bad`."""

    observation_space = spaces.Discrete(3)
    action_space = spaces.Discrete(2)

    def __init__(self, bad: float = float("nan"), at: tuple[int, int] = (3, 2)) -> None:
        self.bad, self.at = bad, at
        self.episode, self.t = 0, 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.episode += 1
        self.t = 0
        return 0, {}

    def step(self, action):
        self.t += 1
        reward = self.bad if (self.episode, self.t) == self.at else 1.0
        return self.t, reward, self.t == 2, False, {}


class ObservationEnv(gym.Env):
    """Discrete(4) observations, except that the second step returns `bad`."""

    observation_space = spaces.Discrete(4)
    action_space = spaces.Discrete(2)

    def __init__(self, bad) -> None:
        self.bad = bad
        self.t = 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return 0, {}

    def step(self, action):
        self.t += 1
        return (self.bad if self.t == 2 else 1), 0.0, self.t >= 3, False, {}


# ------------------------------------------------------------------------------------------ constructors
CONTROL_CASES = [
    ({"gamma": "0.9"}, "gamma"),
    ({"gamma": True}, "gamma"),
    ({"gamma": 1e-300}, "gamma"),
    ({"gamma": 0.0}, "gamma"),
    ({"gamma": float("nan")}, "gamma"),
    ({"gamma": None}, "gamma"),
    ({"alpha": "0.1"}, "alpha"),
    ({"alpha": True}, "alpha"),
    ({"alpha": 0.0}, "alpha"),
    ({"epsilon": "0.1"}, "epsilon"),
    ({"epsilon": True}, "epsilon"),
    ({"epsilon": -0.1}, "epsilon"),
    ({"epsilon": lambda progress: 2.0}, "epsilon"),
    ({"switch_margin": True}, "switch_margin"),
    ({"switch_margin": "1"}, "switch_margin"),
    ({"switch_margin": float("inf")}, "switch_margin"),
    ({"recency": 1.5}, "recency"),
    ({"recency": True}, "recency"),
    ({"recency_horizon": 0}, "recency_horizon"),
    ({"recency_horizon": "never"}, "recency_horizon"),
    ({"recency_horizon": float("inf")}, "recency_horizon"),
    ({"recency_horizon": True}, "recency_horizon"),
    ({"first_visit": 1}, "first_visit"),
    ({"learn_from_truncated": "no"}, "learn_from_truncated"),
    ({"cut_loops": "no"}, "cut_loops"),
    ({"cut_loops": None}, "cut_loops"),
    ({"exploring_starts": "no"}, "exploring_starts"),
    ({"exploring_starts": 0}, "exploring_starts"),
    ({"exploring_starts": None}, "exploring_starts"),
    ({"max_episode_steps": 0}, "max_episode_steps"),
    ({"max_episode_steps": "always"}, "max_episode_steps"),
    ({"episodes_per_update": 0}, "episodes_per_update"),
    ({"episodes_per_update": 1.5}, "episodes_per_update"),
    ({"nonfinite_rewards": "ignore"}, "nonfinite_rewards"),
    ({"stats_window_size": 0}, "stats_window_size"),
    ({"stats_window_size": 1.5}, "stats_window_size"),
    ({"verbose": -1}, "verbose"),
    ({"verbose": 2.5}, "verbose"),
    ({"verbose": "x"}, "verbose"),
    ({"seed": 1.5}, "seed"),
    ({"seed": "x"}, "seed"),
    ({"seed": float("nan")}, "seed"),
    ({"seed": -1}, "seed"),
    ({"device": "xyz"}, "device"),
    ({"tensorboard_log": 123}, "tensorboard_log"),
    ({"policy_kwargs": {"q_init": float("nan")}}, "q_init"),
    ({"policy_kwargs": {"q_init": float("inf")}}, "q_init"),
    ({"policy_kwargs": {"q_init": "0"}}, "q_init"),
    ({"policy_kwargs": {"epsilon": 2}}, "epsilon"),
    ({"policy_kwargs": {"width": 3}}, "policy_kwargs"),
    ({"policy_kwargs": [1]}, "policy_kwargs"),
]


def case_id(kwargs: dict) -> str:
    """The case's arguments, a callable by name (its repr holds an address, which differs between xdist workers)."""
    return str({key: "<callable>" if callable(value) else value for key, value in kwargs.items()})


@pytest.mark.parametrize("kwargs, name", CONTROL_CASES, ids=[case_id(c[0]) for c in CONTROL_CASES])
def test_bad_constructor_arguments_are_refused(kwargs, name):
    with pytest.raises(ValueError, match=name):
        MonteCarloControl("TabularPolicy", grid(), **kwargs)


@pytest.mark.parametrize(
    "policy, env, name",
    [
        (123, grid(), "policy"),
        ("MlpPolicy", grid(), "policy"),
        ("TabularPolicy", 123, "env"),
        ("TabularPolicy", object(), "env"),
        ("TabularPolicy", "NoSuchEnv-v0", "NoSuchEnv"),
    ],
)
def test_bad_policy_or_env_is_refused(policy, env, name):
    with pytest.raises((ValueError, gym.error.Error), match=name):
        MonteCarloControl(policy, env)


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"gamma": "1"}, "gamma"),
        ({"recency": -1}, "recency"),
        ({"recency_horizon": -5}, "recency_horizon"),
        ({"deterministic": "yes"}, "deterministic"),
    ],
)
def test_bad_prediction_arguments_are_refused(kwargs, name):
    with pytest.raises(ValueError, match=name):
        MonteCarloPrediction(np.zeros(12, dtype=np.int64), grid(), **kwargs)


def test_good_values_at_the_edges_are_accepted():
    model = MonteCarloControl(
        "TabularPolicy", grid(), gamma=1, alpha=1, epsilon=np.float32(0.5), seed=np.int64(3), verbose=np.int64(0)
    )
    assert model.gamma == 1.0 and model.alpha == 1.0 and model.exploration_rate == 0.5 and model.seed == 3
    assert MonteCarloControl("TabularPolicy", grid(), device="cuda").device.type == "cpu"  # a warning says so


# ----------------------------------------------------------------------------------------------- learn
def test_learn_takes_integral_floats_as_sb3_does():
    model = MonteCarloControl("TabularPolicy", grid(), seed=0)
    model.learn(1e3)
    assert model.num_timesteps == 1000


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"total_timesteps": 1.5}, "total_timesteps"),
        ({"total_timesteps": -1}, "total_timesteps"),
        ({"total_timesteps": "100"}, "total_timesteps"),
        ({"total_timesteps": True}, "total_timesteps"),
        ({"total_timesteps": 100, "log_interval": 0}, "log_interval"),
        ({"total_timesteps": 100, "log_interval": 2.5}, "log_interval"),
    ],
)
def test_bad_learn_arguments_are_refused(kwargs, name):
    model = MonteCarloControl("TabularPolicy", grid(), seed=0)
    with pytest.raises(ValueError, match=name):
        model.learn(**kwargs)
    assert model.num_timesteps == 0


# --------------------------------------------------------------------------------------------- predict
@pytest.mark.parametrize("bad", [3.0, True, 2.7, np.array([1.0, 2.0]), 12, -1, np.array([[1, 2]])])
def test_predict_refuses_what_is_not_a_state(bad):
    model = MonteCarloControl("TabularPolicy", grid(), seed=0)
    with pytest.raises(ValueError, match="observation"):
        model.predict(bad)


# --------------------------------------------------------------------------------- what an env returns
@pytest.mark.parametrize("bad", [2.7, 7, -1, True, "1"])
def test_an_observation_outside_the_space_is_refused_where_the_env_returns_it(bad):
    model = MonteCarloControl("TabularPolicy", ObservationEnv(bad), exploring_starts=False, seed=0)
    with pytest.raises(ValueError, match=rf"returned the observation {bad!r} at step 2"):
        model.learn(10)


def test_an_observation_outside_the_space_in_a_vec_env_batch_is_refused():
    model = MonteCarloControl("TabularPolicy", grid(3), seed=0)
    model.learn(6)
    with pytest.raises(ValueError, match="env 1 returned observation 99"):
        model.indexer.index_batch(np.array([0, 99, 2]))


def test_a_target_policy_that_returns_no_action_is_refused():
    prediction = MonteCarloPrediction(lambda obs: None, grid(), seed=0)
    with pytest.raises(ValueError, match="returned None for the observation"):
        prediction.learn(10)
    wrong = MonteCarloPrediction(lambda obs: 7, grid(), seed=0)
    with pytest.raises(ValueError, match=r"an action of Discrete\(4\)"):
        wrong.learn(10)


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
def test_a_non_finite_reward_is_refused_where_it_enters(bad):
    model = MonteCarloControl("TabularPolicy", RewardEnv(bad, at=(3, 2)), exploring_starts=False, seed=0)
    with pytest.raises(
        ValueError, match=r"env 0 returned the reward .* at step 2 of an episode, after action \d in state 1"
    ):
        model.learn(100)
    assert np.isfinite(model.q_table).all()
    assert model.visit_counts.sum() == 2 * 2  # the two clean episodes before it, and nothing of the third


def test_a_non_finite_reward_can_skip_its_episode():
    model = MonteCarloControl(
        "TabularPolicy", RewardEnv(float("nan"), at=(3, 2)), exploring_starts=False, nonfinite_rewards="skip", seed=0
    )
    with pytest.warns(UserWarning, match="not learnt from") as record:
        model.learn(20)  # 10 episodes of 2 steps, the third with a NaN
    assert sum("not learnt from" in str(w.message) for w in record) == 1
    assert np.isfinite(model.q_table).all()
    assert model.visit_counts.sum() == 9 * 2  # every episode but the third
    assert model._episode_num == 10


def test_prediction_refuses_non_finite_rewards_too():
    prediction = MonteCarloPrediction(np.zeros(3, dtype=np.int64), RewardEnv(float("nan"), at=(1, 1)), seed=0)
    with pytest.raises(ValueError, match="env 0 returned the reward nan at step 1"):
        prediction.learn(10)
    assert prediction.visit_counts.sum() == 0


# ------------------------------------------------------------------------------------------- memory
def test_a_table_the_machine_cannot_hold_is_refused_with_its_size():
    class Huge(gym.Env):
        observation_space = spaces.Discrete(10**9)
        action_space = spaces.Discrete(4)

        def reset(self, *, seed=None, options=None):
            return 0, {}

        def step(self, action):
            return 0, 0.0, True, False, {}

    with pytest.raises(
        ValueError,
        match=r"Q table of 1,000,000,000 states x 4 actions would need about 96.9 GiB \(104,000,000,000 bytes\)",
    ):
        MonteCarloControl("TabularPolicy", Huge())
    with pytest.raises(ValueError, match="value table of 1,000,000,000 states"):
        MonteCarloPrediction(lambda obs: 0, Huge())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        huge_tuple = spaces.Tuple([spaces.Discrete(10**6)] * 4)  # 10**24 states: no int64 overflow on the way
    with pytest.raises(ValueError, match="would need"):
        MonteCarloControl.policy_aliases["TabularPolicy"](huge_tuple, spaces.Discrete(2))


@pytest.mark.parametrize("kwargs", [{"first_visit": 1}, {"exploring_starts": "no"}])
def test_a_bad_flag_given_to_load_is_a_hyperparameter_error_naming_it(tmp_path, kwargs):
    # The flags are checked by envs.checks.check_flag, whose ValueError load passes on as a HyperparameterError
    # (not as "is not a saved model").
    from sb3_mc.common.hyperparameters import HyperparameterError

    MonteCarloControl("TabularPolicy", grid(), seed=0).save(tmp_path / "mc")
    with pytest.raises(HyperparameterError, match=f"{next(iter(kwargs))} must be True or False"):
        MonteCarloControl.load(tmp_path / "mc", env=grid(), **kwargs)


@pytest.mark.parametrize("algorithm", [MonteCarloControl, OffPolicyMonteCarloControl])
def test_epsilon_in_policy_kwargs_is_refused_naming_the_algorithm_s_own(algorithm):
    with pytest.raises(HyperparameterError, match=rf"pass {algorithm.__name__}\(\.\.\., epsilon=0.5\) instead"):
        algorithm("TabularPolicy", GridWorldVecEnv(2), policy_kwargs={"epsilon": 0.5})


def test_a_bad_value_set_later_is_refused_before_anything_changes(tmp_path):
    model = MonteCarloControl("TabularPolicy", GridWorldVecEnv(2), seed=0)
    model.learn(100)
    before = (model.num_timesteps, model.q_table.copy())
    model.epsilon = "0.3"
    with pytest.raises(HyperparameterError, match="epsilon"):
        model.learn(100)
    model.epsilon = 0.0
    model.gamma = 1.5
    with pytest.raises(ValueError, match="gamma"):
        model.learn(100)
    assert model.num_timesteps == before[0] and np.array_equal(model.q_table, before[1])
    model.gamma = 1.0
    model.epsilon = 2
    with pytest.raises(HyperparameterError, match=r"epsilon must be a number in \[0, 1\]"):
        model.save(tmp_path / "bad")  # a file load() would refuse is never written
    assert not list(tmp_path.iterdir())
    model.epsilon = 0.0
    model.save(tmp_path / "mc")
    with pytest.raises(ValueError, match=r"epsilon must be a number in \[0, 1\]"):
        MonteCarloControl.load(tmp_path / "mc", env=GridWorldVecEnv(2), epsilon=2.0)


@pytest.mark.parametrize(
    "bad, message",
    [
        ("reset", "mixing Gym API"),
        ({"obs": 1}, "got a dict"),
        ("x", "no observation"),
        (None, "no observation"),
        ([object()], "not made of numbers|does not fit"),
    ],
)
@pytest.mark.parametrize("env_id", ["GridWorld4x3-v0", "Blackjack-v1"])
def test_predict_refuses_what_is_no_observation(env_id, bad, message):
    model = MonteCarloControl("TabularPolicy", env_id, seed=0)
    if bad == "reset":
        bad = gym.make(env_id).reset(seed=0)  # (obs, info): the Gymnasium API, not the VecEnv one
    for predict in (model.predict, model.policy.predict):
        with pytest.raises(ValueError, match=message):
            predict(bad)
    prediction = MonteCarloPrediction(np.zeros(model.n_states, dtype=np.int64), env_id, seed=0)
    with pytest.raises(ValueError, match=message):
        prediction.predict(bad)
