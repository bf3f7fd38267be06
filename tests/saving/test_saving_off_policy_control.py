"""Saving and loading a `sb3_mc.OffPolicyMonteCarloControl`: an exact round trip, the running episodes and their
behaviour probabilities kept across a load, and the files of other algorithms refused."""

from __future__ import annotations

import numpy as np
import pytest
from off_policy_control_helpers import make_model

from envs import GridWorldVecEnv
from sb3_mc import OffPolicyMonteCarloControl
from sb3_mc.off_policy_control.behaviour_log import BehaviourLog


def test_save_load_round_trip_is_exact(tmp_path):
    table = np.full((12, 4), 0.25)
    table[8] = [0.1, 0.6, 0.2, 0.1]
    model = make_model(GridWorldVecEnv(4, exploring_starts=True), behaviour=table, gamma=0.95, recency=2, seed=0)
    model.learn(10_000)
    model.save(tmp_path / "off")
    loaded = OffPolicyMonteCarloControl.load(tmp_path / "off", env=GridWorldVecEnv(4))
    for name in ("q_table", "cumulative_weights", "visit_counts", "greedy_policy", "behaviour"):
        assert np.array_equal(getattr(loaded, name), getattr(model, name)), name
    for name in ("gamma", "recency", "first_visit", "exploring_starts", "num_timesteps", "epsilon"):
        assert getattr(loaded, name) == getattr(model, name), name
    states = np.flatnonzero(model.visited)  # a nearly uniform behaviour learns little far from the ends
    assert states.size >= 4
    np.testing.assert_array_equal(loaded.predict(states, deterministic=True)[0], model.greedy_policy[states])
    loaded.learn(1_000, reset_num_timesteps=False)
    assert loaded.num_timesteps == 11_000 and loaded.visit_counts.sum() > model.visit_counts.sum()
    with pytest.raises(ValueError, match="epsilon is for"):
        OffPolicyMonteCarloControl.load(tmp_path / "off", env=GridWorldVecEnv(4), epsilon=0.2)


def test_load_without_reset_goes_on_with_the_running_episodes_and_their_probabilities(tmp_path):
    env = GridWorldVecEnv(4, seed=0, exploring_starts=True)
    model = make_model(env, epsilon=0.5, seed=0)
    model.learn(37)
    running = model._log.running()
    model.save(tmp_path / "off")
    loaded = OffPolicyMonteCarloControl.load(tmp_path / "off", env=env, force_reset=False)
    assert isinstance(loaded._log, BehaviourLog)
    again = loaded._log.running()
    for key in ("lengths", "states", "actions", "behaviour"):
        np.testing.assert_array_equal(again[key], running[key])
    loaded.learn(400, reset_num_timesteps=False)
    assert loaded.num_timesteps == 440


def test_load_refuses_other_algorithms_files(tmp_path):
    from sb3_mc import MonteCarloControl

    MonteCarloControl("TabularPolicy", GridWorldVecEnv(2), seed=0).save(tmp_path / "on")
    with pytest.raises(ValueError, match="holds a MonteCarloControl, not an OffPolicyMonteCarloControl"):
        OffPolicyMonteCarloControl.load(tmp_path / "on")
    with open(tmp_path / "on.zip", "rb") as file:
        with pytest.raises(ValueError, match="holds a MonteCarloControl"):
            OffPolicyMonteCarloControl.load(file)
        assert isinstance(MonteCarloControl.load(file), MonteCarloControl)  # the file object was put back

    make_model(GridWorldVecEnv(2), seed=0).save(tmp_path / "off")
    assert isinstance(OffPolicyMonteCarloControl.load(tmp_path / "off"), OffPolicyMonteCarloControl)
    with open(tmp_path / "off.zip", "rb") as file:
        assert isinstance(OffPolicyMonteCarloControl.load(file), OffPolicyMonteCarloControl)
    with pytest.raises(FileNotFoundError):
        OffPolicyMonteCarloControl.load(tmp_path / "missing.zip")
