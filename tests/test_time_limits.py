"""How long an episode may run: the env's own time limit, sb3-mc's "auto" cut for envs without one, and the
time limit given to evaluation envs (`sb3_mc.common.time_limits`)."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import VecMonitor

import envs
from sb3_mc import ExploringStarts, MonteCarloControl, dp
from sb3_mc.common.exploring_starts import make_env
from sb3_mc.common.hyperparameters import check_max_episode_steps
from sb3_mc.common.time_limits import auto_steps, env_time_limit, episode_cut, with_time_limit


@pytest.mark.parametrize(
    "make, limit",
    [
        (lambda: make_vec_env("FrozenLake-v1", n_envs=2), 100),  # registered with max_episode_steps=100
        (lambda: make_vec_env("GridWorld4x3-v0", n_envs=2), 1000),
        (lambda: envs.GridWorldVecEnv(2), 1000),
        (lambda: envs.GridWorldVecEnv(2, max_episode_steps=None), None),
        (lambda: make_vec_env("CliffWalking-v1", n_envs=2), None),  # no time limit
        (lambda: VecMonitor(make_vec_env("FrozenLake-v1", n_envs=2)), 100),  # through a VecEnvWrapper
        (lambda: envs.BlackjackVecEnv(2), None),  # hands end by themselves
    ],
)
@pytest.mark.filterwarnings("ignore:The environment is already wrapped")
def test_env_time_limit(make, limit):
    assert env_time_limit(make()) == limit


def test_auto_cut_only_for_envs_without_a_time_limit():
    assert episode_cut("auto", make_vec_env("FrozenLake-v1", n_envs=1), 16) is None
    assert episode_cut("auto", make_vec_env("CliffWalking-v1", n_envs=1), 48) == 100  # 2 per state, at least 100
    assert episode_cut("auto", envs.GridWorldVecEnv(1, max_episode_steps=None, rows=10, cols=10), 100) == 200
    assert auto_steps(10**6) == 10_000
    assert episode_cut(50, make_vec_env("FrozenLake-v1", n_envs=1), 16) == 50  # a number is used as it is
    assert episode_cut(None, make_vec_env("CliffWalking-v1", n_envs=1), 48) is None


@pytest.mark.parametrize("bad", [0, -3, 2.5, True, "never", [100]])
def test_bad_max_episode_steps(bad):
    with pytest.raises(ValueError, match="max_episode_steps"):
        check_max_episode_steps(bad)
    with pytest.raises(ValueError, match="max_episode_steps"):
        MonteCarloControl("TabularPolicy", envs.GridWorldVecEnv(1), max_episode_steps=bad)


def test_with_time_limit_adds_one_only_where_there_is_none():
    cliff = with_time_limit(gym.make("CliffWalking-v1"))
    assert "TimeLimit" in [c.__name__ for c in type(cliff).__mro__] and cliff._max_episode_steps == 100
    lake = gym.make("FrozenLake-v1")
    assert with_time_limit(lake) is lake
    # a policy that walks into the wall forever: the evaluation still ends, truncated
    cliff.reset(seed=0)
    steps, truncated = 0, False
    while not truncated:
        _, _, terminated, truncated, _ = cliff.step(3)  # LEFT at the start: bump, forever
        assert not terminated
        steps += 1
    assert steps == 100


def test_cut_episodes_restart_in_a_random_state():
    # CliffWalking has no time limit: a greedy policy that bumps into the wall is cut after 100 steps, and the env
    # is reset (DummyVecEnv allows it through env_method), so that ExploringStarts deals a new start each time.
    env = make_vec_env("CliffWalking-v1", n_envs=1, seed=0, wrapper_class=ExploringStarts)
    # never learn: keep looping (stepped, not ended where the loop closes: cut_loops=False)
    model = MonteCarloControl("TabularPolicy", env, seed=0, episodes_per_update=10**6, cut_loops=False)
    model.greedy_policy[:] = 3  # LEFT everywhere: from most cells a walk into the left wall, forever
    starts = set()

    def record(locals_, _globals) -> bool:
        if model._at_start[0]:
            starts.add(int(np.asarray(model._last_obs).reshape(-1)[0]))
        return True

    with pytest.warns(UserWarning, match="without ending"):
        model.learn(3000, callback=record)
    assert model._episodes_seen >= 20  # cut after 100 steps each (or ended earlier)
    assert len(starts) > 10  # the cuts restarted the env in random states, not where it was stuck


def test_cliff_walking_is_solved_with_defaults():
    # As `sb3-mc train --env CliffWalking-v1 --n-envs 8` makes it: ExploringStarts, no time limit, the "auto" cut
    # of 100 steps, and greedy loops ended where they close (deterministic by its model). Optimal (-13, along
    # the cliff) on seeds 0-7 after 40k steps; with cut_loops=False three of those seeds still loop (-inf).
    env = make_vec_env(lambda: make_env("CliffWalking-v1", exploring_starts=True), n_envs=8, seed=0)
    model = MonteCarloControl("TabularPolicy", env, seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        model.learn(40_000)
    base = gym.make("CliffWalking-v1").unwrapped
    assert dp.policy_evaluation(base, model.greedy_policy, gamma=1.0)[36] == -13.0


def test_throwing_away_most_episodes_as_truncated_is_said_once():
    # Taxi's 200-step limit cuts nearly every episode of the first policies: with learn_from_truncated=False
    # almost nothing is learnt, which a user must be told rather than find out from the table.
    model = MonteCarloControl("TabularPolicy", "Taxi-v4", seed=0, learn_from_truncated=False)
    with pytest.warns(UserWarning, match=r"of the \d+ episodes of this learn\(\) were cut by a time limit") as record:
        model.learn(20_000)
    message = str(next(r.message for r in record if "learn_from_truncated" in str(r.message)))
    assert "learn_from_truncated=True" in message and f"{int(model.visited.sum())} of 500 states" in message
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)
        model.learn(2_000)  # once per model


def test_learning_from_truncated_episodes_says_nothing_of_them():
    model = MonteCarloControl("TabularPolicy", "FrozenLake-v1", seed=0, learn_from_truncated=False)
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)
        model.learn(5_000)  # episodes end in holes and at the goal, rarely at the 100-step limit
    assert model.visited.sum() == 11


def refusing_early_resets(env_id: str, n_envs: int = 1):
    """The env id's envs with exploring starts, in SB3's Monitor made with allow_early_resets=False."""
    make = lambda: make_env(env_id, exploring_starts=True)  # noqa: E731
    return make_vec_env(make, n_envs=n_envs, seed=0, monitor_kwargs={"allow_early_resets": False})


def test_a_monitor_that_refuses_early_resets_is_said_once_and_the_cut_episodes_go_on():
    # CliffWalking has no time limit, so the "auto" cut ends a looping episode after 100 steps and resets its env;
    # SB3's Monitor(allow_early_resets=False) refuses that reset with a RuntimeError.
    model = MonteCarloControl("TabularPolicy", refusing_early_resets("CliffWalking-v1"), seed=0, cut_loops=False)
    model.greedy_policy[:] = 3  # LEFT everywhere: a walk into the left wall, forever
    with pytest.warns(UserWarning) as record:
        model.learn(1_000)
    refused = [str(w.message) for w in record if "refused to reset" in str(w.message)]
    assert len(refused) == 1 and "allow early resets" in refused[0]  # Monitor's own words, passed on
    assert model.num_timesteps == 1_000 and model._long_cuts >= 2


def test_greedy_loops_are_stepped_where_the_monitor_refuses_early_resets():
    model = MonteCarloControl("TabularPolicy", refusing_early_resets("Taxi-v4", n_envs=2), seed=5)
    model.learn(1_000)  # no RuntimeError from the Monitor: nothing is reset early
    assert model._loops is None and model.num_timesteps == 1_000
