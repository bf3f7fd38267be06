"""Saving and loading a `sb3_mc.MonteCarloPrediction`, on policy and off: the tables, an array policy or behaviour
that comes back with the model, a callable that must be given back, loading into other envs or with an env id."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from prediction_helpers import assert_same_estimates, soft
from world_facts import START

import envs
from sb3_mc import MonteCarloPrediction


def es_vec_env(seed: int = 0) -> envs.GridWorldVecEnv:
    return envs.GridWorldVecEnv(8, exploring_starts=True, seed=seed)


def test_save_load_round_trip_with_an_array_policy(tmp_path, optimal_policy):
    model = MonteCarloPrediction(optimal_policy, es_vec_env(), first_visit=False, seed=0)
    model.learn(5_000)
    path = tmp_path / "prediction.zip"
    model.save(path)

    loaded = MonteCarloPrediction.load(path, env=es_vec_env(1))
    assert isinstance(loaded, MonteCarloPrediction)
    assert_same_estimates(loaded, model)
    assert loaded.first_visit is False and loaded.gamma == model.gamma
    np.testing.assert_array_equal(np.asarray(loaded.target_policy), optimal_policy)
    assert loaded.predict(START)[0] == optimal_policy[START]

    before = loaded.visit_counts.copy()
    loaded.learn(2_000)  # the array came back with the model: nothing else is needed
    assert np.all(loaded.visit_counts >= before) and loaded.visit_counts.sum() > before.sum()

    without_env = MonteCarloPrediction.load(path)
    assert_same_estimates(without_env, model)


def test_save_load_with_a_callable_policy_needs_it_back(tmp_path, optimal_policy):
    def follow_table(obs):
        return int(optimal_policy[obs])

    model = MonteCarloPrediction(follow_table, es_vec_env(), seed=0)
    model.learn(5_000)
    path = tmp_path / "prediction.zip"
    model.save(path)

    loaded = MonteCarloPrediction.load(path, env=es_vec_env(1))
    assert_same_estimates(loaded, model)
    assert loaded.target_policy is None  # callables are not saved
    with pytest.raises(ValueError, match="target_policy"):
        loaded.learn(100)

    resumed = MonteCarloPrediction.load(path, env=es_vec_env(2), target_policy=follow_table)
    assert_same_estimates(resumed, model)
    before = resumed.visit_counts.copy()
    resumed.learn(2_000)
    assert np.all(resumed.visit_counts >= before)
    assert resumed.visit_counts.sum() > before.sum()


def test_loading_into_an_env_with_other_spaces_raises(tmp_path, optimal_policy):
    model = MonteCarloPrediction(optimal_policy, es_vec_env(), seed=0)
    model.learn(500)
    path = tmp_path / "prediction.zip"
    model.save(path)
    with pytest.raises(ValueError):
        MonteCarloPrediction.load(path, env=gym.make("FrozenLake-v1"))
    with pytest.raises(ValueError):
        MonteCarloPrediction.load(path, env=gym.make("GridWorld-v0", rows=4, cols=4))


def test_loading_with_an_env_id_keeps_exploring_starts(tmp_path, optimal_policy):
    # The constructor makes an env id with random starts when exploring_starts=True; load(path, env=<id>)
    # should give the same env back, or the loaded model silently stops estimating cells 10 and 11.
    model = MonteCarloPrediction(optimal_policy, "GridWorld4x3-v0", exploring_starts=True, seed=0)
    model.learn(500)
    path = tmp_path / "prediction.zip"
    model.save(path)
    loaded = MonteCarloPrediction.load(path, env="GridWorld4x3-v0")
    assert loaded.exploring_starts is True
    before = loaded.visit_counts[[10, 11]].copy()
    loaded.learn(3_000, reset_num_timesteps=False)
    assert np.all(loaded.visit_counts[[10, 11]] > before)  # off the optimal path: reached by random starts only
    assert loaded.env.get_attr("exploring_starts") == [False]  # which are on only inside learn


@pytest.mark.parametrize("estimator", ["weighted", "ordinary"])
def test_save_load_round_trips_the_tables_and_an_array_behaviour(tmp_path, optimal_policy, estimator):
    behaviour = soft(optimal_policy, 0.5)
    env = envs.GridWorldVecEnv(8, seed=0, exploring_starts=True)
    model = MonteCarloPrediction(
        optimal_policy, env, behaviour_policy=behaviour, importance_sampling=estimator, first_visit=False, seed=0
    )
    model.learn(5_000)
    model.save(tmp_path / "model")
    loaded = MonteCarloPrediction.load(tmp_path / "model", env=envs.GridWorldVecEnv(8, seed=1, exploring_starts=True))
    assert loaded.off_policy and loaded.importance_sampling == estimator and loaded.first_visit is False
    np.testing.assert_array_equal(loaded.behaviour_policy, behaviour)
    for table in ("values", "return_weights", "visit_counts", "visited"):
        np.testing.assert_array_equal(getattr(loaded, table), getattr(model, table))
    before = loaded.visit_counts.sum()
    loaded.learn(2_000)  # the behaviour came back with the model
    assert loaded.visit_counts.sum() > before
    uniform = MonteCarloPrediction(optimal_policy, env, behaviour_policy="uniform", importance_sampling=estimator)
    uniform.save(tmp_path / "uniform")
    assert MonteCarloPrediction.load(tmp_path / "uniform").behaviour_policy == "uniform"


def test_a_callable_behaviour_is_not_saved_and_is_given_back_on_loading(tmp_path, optimal_policy):
    def uniform(obs):
        return [0.25] * 4

    model = MonteCarloPrediction(optimal_policy, envs.GridWorldVecEnv(4, seed=0), behaviour_policy=uniform, seed=0)
    model.learn(2_000)
    model.save(tmp_path / "model")
    loaded = MonteCarloPrediction.load(tmp_path / "model", env=envs.GridWorldVecEnv(4, seed=0))
    assert loaded.off_policy and loaded.behaviour_policy is None
    np.testing.assert_array_equal(loaded.values, model.values)
    with pytest.raises(ValueError, match=r"no behaviour_policy .*load\(path, env, behaviour_policy=\.\.\.\)"):
        loaded.learn(100)
    resumed = MonteCarloPrediction.load(tmp_path / "model", env=envs.GridWorldVecEnv(4), behaviour_policy=uniform)
    resumed.learn(1_000)
    assert resumed.visit_counts.sum() > model.visit_counts.sum()
