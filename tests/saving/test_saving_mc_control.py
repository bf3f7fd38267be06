"""Saving and loading a `sb3_mc.MonteCarloControl`: round trips, parameters, the policy alone, loading without an
env or into another, refusals at load, and learning that goes on after a load (worlds: see mc_control_helpers.py)."""

from __future__ import annotations

import os
import zipfile

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from mc_control_helpers import RIGHT, corridor_vec_env, make_model, off_greedy_share

from envs import GridWorldVecEnv
from sb3_mc import MonteCarloControl, TabularPolicy
from sb3_mc.common.episode_log import EpisodeBatch


def test_construct_without_env_for_load(tmp_path):
    model = make_model(None, _init_setup_model=False)
    assert model.env is None
    trained = make_model("GridWorld4x3-v0", seed=0).learn(300)
    trained.save(tmp_path / "model.zip")
    loaded = MonteCarloControl.load(tmp_path / "model.zip")
    assert loaded.env is None
    np.testing.assert_array_equal(loaded.q_table, trained.q_table)
    action, _ = loaded.predict(8, deterministic=True)
    assert action == trained.greedy_policy[8]
    with pytest.raises(ValueError, match="env"):
        loaded.learn(10)


def test_save_load_round_trip(tmp_path):
    model = make_model(
        GridWorldVecEnv(4, exploring_starts=True),
        gamma=0.95,
        alpha=0.2,
        recency=3,
        epsilon=0.05,
        first_visit=False,
        exploring_starts=True,
        seed=0,
    )
    model.learn(2000)
    model.save(tmp_path / "mc.zip")
    loaded = MonteCarloControl.load(tmp_path / "mc.zip", env=GridWorldVecEnv(4))
    assert np.array_equal(loaded.q_table, model.q_table)
    assert np.array_equal(loaded.visit_counts, model.visit_counts)
    assert np.array_equal(loaded.greedy_policy, model.greedy_policy)
    for name in ("gamma", "alpha", "recency", "epsilon", "first_visit", "exploring_starts", "num_timesteps"):
        assert getattr(loaded, name) == getattr(model, name), name
    states = np.arange(12)
    np.testing.assert_array_equal(
        loaded.predict(states, deterministic=True)[0], model.predict(states, deterministic=True)[0]
    )


def test_get_and_set_parameters():
    model = make_model(GridWorldVecEnv(4, exploring_starts=True), seed=0)
    model.learn(1000)
    params = model.get_parameters()
    assert set(params["policy"]) >= {"q_table", "visit_counts", "greedy_actions"}
    other = make_model(GridWorldVecEnv(4, exploring_starts=True), seed=1)
    other.set_parameters(params)
    assert np.array_equal(other.q_table, model.q_table)
    assert np.array_equal(other.visit_counts, model.visit_counts)
    assert np.array_equal(other.greedy_policy, model.greedy_policy)
    # learning after set_parameters writes into the policy's tables (what get_parameters and save see)
    other.learn(400)
    assert other.get_parameters()["policy"]["visit_counts"].sum().item() > model.visit_counts.sum()
    assert np.array_equal(other.get_parameters()["policy"]["q_table"].numpy(), other.q_table)


def test_policy_save_and_load(tmp_path):
    model = make_model(GridWorldVecEnv(4, exploring_starts=True), seed=0)
    model.learn(1000)
    model.policy.save(tmp_path / "policy.pth")
    policy = TabularPolicy.load(tmp_path / "policy.pth")
    assert np.array_equal(policy.q_values, model.q_table)
    assert np.array_equal(policy.counts, model.visit_counts)
    assert np.array_equal(policy.greedy, model.greedy_policy)
    states = np.arange(12)
    np.testing.assert_array_equal(policy.predict(states, deterministic=True)[0], model.greedy_policy)
    assert policy(th.as_tensor(states)).tolist() == model.greedy_policy.tolist()


def test_load_into_env_with_other_spaces_raises(tmp_path):
    make_model("GridWorld4x3-v0").save(tmp_path / "mc.zip")
    with pytest.raises(ValueError, match="space"):
        MonteCarloControl.load(tmp_path / "mc.zip", env=gym.make("FrozenLake-v1"))


@pytest.mark.parametrize("content", [os.urandom(2048), b"this is not a model\n"], ids=["random", "text"])
def test_load_corrupt_file_raises_value_error(tmp_path, content):
    path = tmp_path / "corrupt.zip"
    path.write_bytes(content)
    with pytest.raises(ValueError):
        MonteCarloControl.load(path)


def test_load_zip_without_model_raises_value_error(tmp_path):
    path = tmp_path / "other.zip"
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("readme.txt", "hello")
    with pytest.raises(ValueError):
        MonteCarloControl.load(path)


def test_load_missing_file_raises_file_not_found(tmp_path):
    with pytest.raises(FileNotFoundError):
        MonteCarloControl.load(tmp_path / "nothing_here.zip")


def test_load_then_learn_continues(tmp_path):
    model = make_model(GridWorldVecEnv(4, exploring_starts=True), seed=0)
    model.learn(800)
    model.save(tmp_path / "mc.zip")
    loaded = MonteCarloControl.load(tmp_path / "mc.zip", env=GridWorldVecEnv(4, exploring_starts=True))
    loaded.learn(800, reset_num_timesteps=False)
    assert loaded.num_timesteps == 1600
    assert np.all(loaded.visit_counts >= model.visit_counts)
    assert loaded.visit_counts.sum() > model.visit_counts.sum()


def two_batches() -> tuple[EpisodeBatch, EpisodeBatch]:
    first = EpisodeBatch(
        states=np.array([[8, 8], [9, 4], [10, 0]]),
        actions=np.array([[1, 0], [1, 1], [1, 0]]),
        rewards=np.array([[-0.04, -0.04], [-0.04, 0.0], [1.0, 0.0]]),
        valid=np.array([[True, True], [True, False], [True, False]]),
        lengths=np.array([3, 1]),
        envs=np.array([0, 1]),
    )
    second = EpisodeBatch(
        states=np.array([[8], [9], [9], [10]]),
        actions=np.array([[1], [1], [0], [1]]),
        rewards=np.array([[0.5], [-0.04], [-0.04], [-1.0]]),
        valid=np.ones((4, 1), dtype=bool),
        lengths=np.array([4]),
        envs=np.array([0]),
    )
    return first, second


def test_averages_continue_across_save_load(tmp_path):
    first, second = two_batches()
    model = make_model(GridWorldVecEnv(2), seed=0)
    model._train(first)
    model.save(tmp_path / "mc.zip")
    loaded = MonteCarloControl.load(tmp_path / "mc.zip", env=GridWorldVecEnv(2))
    np.testing.assert_array_equal(loaded.greedy_policy, model.greedy_policy)
    reference = make_model(GridWorldVecEnv(2), seed=0)
    reference._train(first)
    # generator states are not saved (as in SB3): give both the same one for the ties of the second batch
    loaded._rng, reference._rng = np.random.default_rng(7), np.random.default_rng(7)
    loaded._train(second)
    reference._train(second)
    assert np.array_equal(loaded.q_table, reference.q_table)
    assert np.array_equal(loaded.visit_counts, reference.visit_counts)
    assert np.array_equal(loaded.greedy_policy, reference.greedy_policy)
    assert loaded.visit_counts[8, RIGHT] == 2  # one return from each batch


@pytest.mark.parametrize("how", ["custom_objects", "keyword"])
def test_epsilon_given_at_load_takes_effect(tmp_path, how):
    model = MonteCarloControl("TabularPolicy", GridWorldVecEnv(8, seed=0), exploring_starts=False, seed=0)
    model.learn(1_000)
    model.save(tmp_path / "mc")
    extra = {"custom_objects": {"epsilon": 0.3}} if how == "custom_objects" else {"epsilon": 0.3}
    loaded = MonteCarloControl.load(tmp_path / "mc", env=GridWorldVecEnv(8, seed=1), **extra)
    assert loaded.epsilon == 0.3 and loaded.exploration_rate == 0.3 and loaded.policy.epsilon == 0.3
    assert off_greedy_share(loaded) == pytest.approx(0.3 * 3 / 4, abs=0.03)


def test_load_without_reset_goes_on_with_the_running_episode(tmp_path):
    # The corridor's greedy "UP" loops until the 20-step limit: after 7 + 7 steps the episode is still running.
    def start(model: MonteCarloControl) -> MonteCarloControl:
        model.greedy_policy[:] = 0
        return model

    env = corridor_vec_env()
    model = start(MonteCarloControl("TabularPolicy", env, exploring_starts=False, first_visit=False, seed=0))
    model.learn(7)
    model.save(tmp_path / "mc")
    loaded = MonteCarloControl.load(tmp_path / "mc", env=env, force_reset=False)
    assert loaded._last_obs is not None
    loaded.learn(13, reset_num_timesteps=False)
    assert loaded.num_timesteps == 20
    # one 20-step episode, not a 13-step piece: 20 visits of (0, UP), every-visit mean -0.25 * 21 / 2
    assert loaded.visit_counts[0, 0] == 20 and loaded.q_table[0, 0] == pytest.approx(-2.625)
    reset = MonteCarloControl.load(tmp_path / "mc", env=corridor_vec_env(), force_reset=True)
    assert reset._last_obs is None
    # A fresh native VecEnv is not where the saved episodes were (a DummyVecEnv would refuse to step unreset)
    with pytest.raises(ValueError, match=r"force_reset=False\) goes on .* this GridWorldVecEnv was never reset"):
        MonteCarloControl.load(tmp_path / "mc", env=corridor_vec_env(), force_reset=False)
