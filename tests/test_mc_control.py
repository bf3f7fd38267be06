"""Tests of `sb3_mc.MonteCarloControl` as a Stable-Baselines3 algorithm, modelled on SB3's own test suite.

Worlds used:

- the 4x3 world of Russell & Norvig (Artificial Intelligence: A Modern Approach, 3rd ed., Figure 17.1;
  `GridWorld4x3-v0`, `GridWorldVecEnv`): 0 1 2 3(+1) / 4 # 6 7(-1) / 8 9 10 11, start 8;
  its optimal policy at gamma = 0.999 is RIGHT on 0-2, UP on 4, 6, 8 and LEFT on 9-11.
- a 1x3 corridor with deterministic moves (`transition=eye(4)`): cells 0, 1 and the terminal 2 (+1); every other
  step pays -0.25 (exactly representable in float32, so the returns below are exact). UP and DOWN bump into the
  edge and stay; RIGHT moves right; LEFT moves left (or stays in 0). With a time limit of 20 steps and a greedy
  policy that starts as "UP everywhere", the episodes can be worked out by hand (see `test_truncated_*`).
"""

from __future__ import annotations

import os
import warnings
import zipfile

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.callbacks import (
    BaseCallback,
    CheckpointCallback,
    EvalCallback,
    LogEveryNTimesteps,
    StopTrainingOnMaxEpisodes,
    StopTrainingOnRewardThreshold,
)
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.logger import KVWriter, Logger, configure
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv
from world_facts import CORRIDOR

from envs import GridWorldEnv, GridWorldVecEnv
from envs.blackjack_vec_env import BlackjackVecEnv
from sb3_mc import ExploringStarts, MonteCarloControl, TabularPolicy, dp
from sb3_mc import blackjack_model as bm
from sb3_mc.common.averaging import auto_recency
from sb3_mc.common.episode_log import EpisodeBatch, EpisodeLog
from sb3_mc.common.tabular_algorithm import update_rule

UP, RIGHT, DOWN, LEFT = 0, 1, 2, 3
FREE_4X3 = [0, 1, 2, 4, 6, 8, 9, 10, 11]


def corridor_env(max_episode_steps: int = 20) -> gym.Env:
    return gym.make("GridWorld-v0", max_episode_steps=max_episode_steps, **CORRIDOR)


def make_model(env, **kwargs) -> MonteCarloControl:
    return MonteCarloControl("TabularPolicy", env, **kwargs)


def start_from_up(model: MonteCarloControl) -> MonteCarloControl:
    """Greedy "UP everywhere", and untried actions ranked UP > RIGHT > DOWN > LEFT by their initial Q (no ties).

    The random initial policy and the random tie breaks are replaced by a fixed order, so that the episodes
    of the hand-worked tests below can be worked out by hand. The first return of a pair replaces its initial
    value (sample averages), so the order only matters among actions never tried.
    """
    model.greedy_policy[:] = UP
    model.q_table[:] = -1e-6 * np.arange(model.n_actions)
    return model


# ------------------------------------------------------------------------------ helper environments
class SpaceEnv(gym.Env):
    """An env that only has spaces: one-step episodes with random observations."""

    def __init__(self, observation_space: spaces.Space, action_space: spaces.Space | None = None) -> None:
        self.observation_space = observation_space
        self.action_space = action_space or spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return self.observation_space.sample(), {}

    def step(self, action):
        return self.observation_space.sample(), 0.0, True, False, {}


class OffsetWalkEnv(gym.Env):
    """Observations Discrete(5, start=-2), actions Discrete(3, start=1): action a moves by a - 2.

    Starts at -2; reaching 2 ends the episode with reward 1, every other step pays -0.1; episodes are cut after
    10 steps. Rejects actions outside its action space, so an algorithm that forgets the action offset fails here.
    """

    def __init__(self) -> None:
        self.observation_space = spaces.Discrete(5, start=-2)
        self.action_space = spaces.Discrete(3, start=1)
        self.pos = -2
        self.steps = 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.pos = -2
        self.steps = 0
        return self.pos, {}

    def step(self, action):
        if not self.action_space.contains(action):
            raise ValueError(f"action {action!r} outside {self.action_space}")
        self.pos = int(np.clip(self.pos + int(action) - 2, -2, 2))
        self.steps += 1
        done = self.pos == 2
        return self.pos, 1.0 if done else -0.1, done, self.steps >= 10 and not done, {}


class GridMultiDiscreteEnv(gym.Env):
    """A 2x3 grid observed as MultiDiscrete([2, 3]) (row, col); the goal is (1, 2). Actions: 0 down, 1 right.

    Episodes are cut after 10 steps.
    """

    def __init__(self) -> None:
        self.observation_space = spaces.MultiDiscrete([2, 3])
        self.action_space = spaces.Discrete(2)
        self.pos = np.zeros(2, dtype=np.int64)
        self.steps = 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.pos = np.zeros(2, dtype=np.int64)
        self.steps = 0
        return self.pos.copy(), {}

    def step(self, action):
        if int(action) == 0:
            self.pos[0] = min(self.pos[0] + 1, 1)
        else:
            self.pos[1] = min(self.pos[1] + 1, 2)
        self.steps += 1
        done = bool(self.pos[0] == 1 and self.pos[1] == 2)
        return self.pos.copy(), 1.0 if done else -0.1, done, self.steps >= 10 and not done, {}


class CountingEnv(GridWorldEnv):
    """The 4x3 world, counting how many times it was constructed."""

    built = 0

    def __init__(self, **kwargs) -> None:
        type(self).built += 1
        super().__init__(**kwargs)


if "SB3MCTestCounting-v0" not in gym.registry:
    gym.register(id="SB3MCTestCounting-v0", entry_point=CountingEnv, max_episode_steps=100)


class ResetCounter(gym.Wrapper):
    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.resets = 0

    def reset(self, **kwargs):
        self.resets += 1
        return self.env.reset(**kwargs)


class CountSteps(BaseCallback):
    def __init__(self, stop_at: int | None = None) -> None:
        super().__init__()
        self.calls = 0
        self.stop_at = stop_at
        self.started = self.ended = 0
        self.seen_locals: dict = {}

    def _on_training_start(self) -> None:
        self.started += 1

    def _on_training_end(self) -> None:
        self.ended += 1

    def _on_step(self) -> bool:
        self.calls += 1
        if self.calls == 1:
            self.seen_locals = {k: self.locals.get(k) for k in ("dones", "new_obs", "infos", "rewards", "actions")}
        return self.stop_at is None or self.calls < self.stop_at


class CountingWriter(KVWriter):
    def __init__(self) -> None:
        self.dumps: list[dict] = []

    def write(self, key_values, key_excluded, step=0) -> None:
        self.dumps.append(dict(key_values))

    def close(self) -> None:
        pass


# -------------------------------------------------------------------------------- construction
def test_construct_with_env_id():
    model = make_model("GridWorld4x3-v0", exploring_starts=True)
    assert isinstance(model.policy, TabularPolicy)
    assert model.env.num_envs == 1
    assert model.env.get_attr("exploring_starts") == [False]  # random starts are on only inside learn
    assert model.q_table.shape == (12, 4) and model.q_table.dtype == np.float64
    assert model.visit_counts.shape == (12, 4) and model.visit_counts.dtype == np.int64
    assert model.greedy_policy.shape == (12,)
    assert not model.q_table.any() and not model.visit_counts.any()
    assert model.gamma == 1.0 and model.exploring_starts is True


def test_construct_with_env_none():
    # Either a model without env (to be given one by set_env) or a clear ValueError; not an AttributeError.
    try:
        model = make_model(None)
    except ValueError as error:
        assert "env" in str(error)
    else:
        assert model.env is None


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


def test_q_init():
    model = make_model("GridWorld4x3-v0", policy_kwargs={"q_init": 1.5})
    assert np.all(model.q_table == 1.5)
    with pytest.raises(ValueError, match="policy_kwargs"):
        make_model("GridWorld4x3-v0", policy_kwargs={"net_arch": [64]})


@pytest.mark.parametrize(
    "kwargs",
    [
        {"gamma": 0.0},
        {"gamma": 1.5},
        {"alpha": 0.0},
        {"alpha": 1.5},
        {"epsilon": -0.1},
        {"epsilon": 1.1},
        {"epsilon": lambda progress: 2.0},
        {"recency": -1},
        {"recency": 1.5},
        {"switch_margin": -1},
        {"max_episode_steps": 0},
        {"episodes_per_update": 0},
        {"first_visit": "yes"},
        {"exploring_starts": "yes"},
    ],
    ids=lambda kw: "-".join(f"{k}={getattr(v, '__name__', v)}" for k, v in kw.items()),
)
def test_bad_hyperparameters_raise_before_building(kwargs):
    before = CountingEnv.built
    with pytest.raises(ValueError, match=next(iter(kwargs))):
        make_model("SB3MCTestCounting-v0", **kwargs)
    assert CountingEnv.built == before, "the env was built before the hyperparameters were checked"


def test_good_hyperparameter_edges_are_accepted():
    model = make_model(GridWorldVecEnv(2), gamma=1.0, alpha=1.0, epsilon=1.0, recency=0, switch_margin=0.0)
    assert model.alpha == 1.0 and model.epsilon == 1.0 and model.recency == 0
    model = make_model(GridWorldVecEnv(2), epsilon=0.0, max_episode_steps=None, episodes_per_update=1)
    assert model.max_episode_steps is None


@pytest.mark.parametrize("exploring_starts", [True, False])
@pytest.mark.parametrize("env_id, name", [("CartPole-v1", "Box"), ("Pendulum-v1", "Box")])
def test_unsupported_env_ids_raise_value_error(env_id, name, exploring_starts):
    with pytest.raises(ValueError, match=name):
        make_model(env_id, exploring_starts=exploring_starts)


@pytest.mark.parametrize(
    "observation_space, action_space, name",
    [
        (spaces.Dict({"a": spaces.Discrete(3)}), None, "Dict"),
        (spaces.Tuple((spaces.Discrete(3), spaces.Box(0.0, 1.0, shape=(1,)))), None, "Box"),
        (spaces.MultiDiscrete([[2, 3], [4, 5]]), None, "MultiDiscrete"),
        (spaces.Discrete(3), spaces.Box(-1.0, 1.0, shape=(1,)), "Box"),
        (spaces.Discrete(3), spaces.MultiDiscrete([2, 2]), "MultiDiscrete"),
    ],
)
def test_unsupported_spaces_raise_value_error(observation_space, action_space, name):
    with pytest.raises(ValueError, match=name):
        make_model(SpaceEnv(observation_space, action_space), exploring_starts=False)


# ------------------------------------------------------------------------ state indexing, predict
def test_discrete_offsets_for_observations_and_actions():
    model = make_model(OffsetWalkEnv(), exploring_starts=False, epsilon=0.2, seed=0)
    assert model.n_states == 5 and model.n_actions == 3
    model.learn(400)  # would raise inside the env if an action came without its +1 offset
    assert model.visit_counts.sum() > 0
    model.greedy_policy[:] = [0, 1, 2, 0, 1]
    action, state = model.predict(-2, deterministic=True)
    assert state is None and action.shape == () and int(action) == 1
    actions, _ = model.predict(np.array([-2, -1, 0, 1, 2]), deterministic=True)
    assert actions.shape == (5,)
    assert actions.tolist() == [1, 2, 3, 1, 2]
    assert all(model.action_space.contains(int(a)) for a in actions)
    with pytest.raises(ValueError, match="outside"):
        model.predict(3)
    with pytest.raises(ValueError, match="outside"):
        model.predict(np.array([0, -3]))
    # The walker learns to go right (action 3): from -2, returns of -0.1 * steps + 1.
    model.greedy_policy[:] = 0
    model.learn(3000)
    assert model.predict(np.array([-2, -1, 0, 1]), deterministic=True)[0].tolist() == [3, 3, 3, 3]


def test_multidiscrete_observations():
    model = make_model(GridMultiDiscreteEnv(), exploring_starts=True, seed=0)
    assert model.n_states == 6
    model.learn(200)
    action, _ = model.predict(np.array([0, 0]), deterministic=True)
    assert action.shape == ()
    actions, _ = model.predict(np.array([[0, 0], [1, 1], [0, 2]]), deterministic=True)
    assert actions.shape == (3,)
    # visited: (0, 0) = state 0 always; the goal (1, 2) = state 5 is never a decision state.
    assert model.visit_counts[0].sum() > 0 and model.visit_counts[5].sum() == 0
    with pytest.raises(ValueError):
        model.predict(np.array([2, 0]))


def test_blackjack_tuple_observations():
    model = make_model("Blackjack-v1", seed=0)
    assert model.n_states == 704 and model.q_table.shape == (704, 2)
    action, state = model.predict((14, 5, 0), deterministic=True)
    assert state is None and action.shape == ()
    batch = (np.array([14, 20, 12]), np.array([5, 10, 1]), np.array([0, 1, 0]))
    actions, state = model.predict(batch, deterministic=True)
    assert state is None and actions.shape == (3,)
    model.greedy_policy[:] = 0
    model.greedy_policy[14 * 22 + 5 * 2 + 0] = 1
    assert int(model.predict((14, 5, 0), deterministic=True)[0]) == 1
    assert model.predict(batch, deterministic=True)[0].tolist() == [1, 0, 0]
    with pytest.raises(ValueError, match="outside"):
        model.predict((40, 5, 0))
    # the observations of a VecEnv reset go through predict as they are
    obs = model.env.reset()
    assert model.predict(obs)[0].shape == (1,)


def test_predict_deterministic_is_greedy_and_epsilon_one_is_uniform():
    model = make_model(GridWorldVecEnv(4), epsilon=1.0, seed=0)
    rng = np.random.default_rng(0)
    model.greedy_policy[:] = rng.integers(0, 4, size=12)
    states = np.arange(12)
    actions, state = model.predict(states, deterministic=True)
    assert state is None
    np.testing.assert_array_equal(actions, model.greedy_policy)
    random_actions, _ = model.predict(np.full(4000, 8), deterministic=False)
    counts = np.bincount(random_actions, minlength=4)
    assert np.all(np.abs(counts - 1000) < 120), counts
    greedy_model = make_model(GridWorldVecEnv(4), epsilon=0.0)
    greedy_model.greedy_policy[8] = LEFT
    assert np.all(greedy_model.predict(np.full(100, 8), deterministic=False)[0] == LEFT)


def test_exploring_starts_first_action_is_uniform_then_greedy():
    model = make_model(GridWorldVecEnv(4), exploring_starts=True, epsilon=0.0, seed=0)
    model.greedy_policy[:] = DOWN
    first = model._select_actions(np.full(4000, 8), np.ones(4000, dtype=bool))
    assert np.all(np.abs(np.bincount(first, minlength=4) - 1000) < 120)
    later = model._select_actions(np.full(100, 8), np.zeros(100, dtype=bool))
    assert np.all(later == DOWN)


def test_epsilon_schedule_is_followed():
    model = make_model(GridWorldVecEnv(4, exploring_starts=True), epsilon=lambda progress: 0.5 * progress, seed=0)
    assert model.exploration_rate == 0.5
    seen = []

    class Record(BaseCallback):
        def _on_step(self) -> bool:
            seen.append(self.model.exploration_rate)
            return True

    model.learn(400, callback=Record())
    assert seen[0] == pytest.approx(0.5 * (1 - 4 / 400), abs=0.01)
    assert seen[-1] == pytest.approx(0.0, abs=0.01)
    assert all(a >= b for a, b in zip(seen, seen[1:], strict=False))
    assert model.policy.epsilon == model.exploration_rate


# ----------------------------------------------------------------------------------- learn loop
def test_learn_exact_timesteps_one_env():
    model = make_model("GridWorld4x3-v0", seed=0)
    callback = CountSteps()
    assert model.learn(64, callback=callback) is model
    assert model.num_timesteps == 64
    assert callback.calls == 64
    assert callback.started == 1 and callback.ended == 1


def test_learn_timesteps_rounds_up_to_n_envs():
    model = make_model(GridWorldVecEnv(8, exploring_starts=True), seed=0)
    callback = CountSteps()
    model.learn(100, callback=callback)
    assert model.num_timesteps == 104
    assert callback.calls == 13


def test_callback_returning_false_stops_at_that_step():
    model = make_model(GridWorldVecEnv(4, exploring_starts=True), seed=0)
    callback = CountSteps(stop_at=5)
    model.learn(10_000, callback=callback)
    assert callback.calls == 5
    assert model.num_timesteps == 20
    assert callback.ended == 1


def test_update_locals_gives_dones_new_obs_infos():
    model = make_model(GridWorldVecEnv(3, exploring_starts=True), seed=0)
    callback = CountSteps()
    model.learn(30, callback=callback)
    seen = callback.seen_locals
    assert np.asarray(seen["dones"]).shape == (3,)
    assert np.asarray(seen["new_obs"]).shape == (3,)
    assert isinstance(seen["infos"], list) and len(seen["infos"]) == 3
    assert np.asarray(seen["rewards"]).shape == (3,)


def test_reset_num_timesteps_false_continues_the_running_episode():
    # The corridor loops on UP (every visit: 20 steps of (0, UP) make one 20-step episode) until the time limit.
    env = ResetCounter(corridor_env())
    model = start_from_up(make_model(env, exploring_starts=False, first_visit=False, seed=0))
    model.learn(7)
    first_obs = model._last_obs.copy()
    model.learn(7, reset_num_timesteps=False)
    assert env.resets == 1, "continuing learn() must not reset the env"
    assert model.num_timesteps == 14
    assert model.visit_counts.sum() == 0  # the episode is still running
    model.learn(6, reset_num_timesteps=False)
    assert model.num_timesteps == 20
    # One episode of 20 steps, not two pieces: 20 visits of (0, UP) whose every-visit mean is -0.25 * 21 / 2.
    assert model.visit_counts[0, UP] == 20 and model.visit_counts.sum() == 20
    assert model.q_table[0, UP] == pytest.approx(-2.625)
    assert len(model.ep_info_buffer) == 1 and model.ep_info_buffer[0]["l"] == 20
    np.testing.assert_array_equal(first_obs, [0])
    model.learn(5)  # reset_num_timesteps=True: counters restart and the env is reset
    assert env.resets == 3  # + the auto-reset after the time limit
    assert model.num_timesteps == 5


def test_learn_twice_with_reset_keeps_the_tables():
    model = make_model(GridWorldVecEnv(4, exploring_starts=True), seed=0)
    model.learn(400)
    counts = model.visit_counts.copy()
    model.learn(400)
    assert model.num_timesteps == 400
    assert np.all(model.visit_counts >= counts) and model.visit_counts.sum() > counts.sum()


def test_eval_callback(tmp_path):
    eval_env = Monitor(gym.make("GridWorld4x3-v0"))
    callback = EvalCallback(
        eval_env, eval_freq=100, n_eval_episodes=2, log_path=str(tmp_path), best_model_save_path=str(tmp_path)
    )
    model = make_model("GridWorld4x3-v0", seed=0)
    model.learn(300, callback=callback)
    data = np.load(tmp_path / "evaluations.npz")
    assert data["timesteps"].tolist() == [100, 200, 300]
    assert data["results"].shape == (3, 2)
    assert (tmp_path / "best_model.zip").exists()
    best = MonteCarloControl.load(tmp_path / "best_model.zip")
    assert best.q_table.shape == (12, 4)


def test_checkpoint_callback(tmp_path):
    callback = CheckpointCallback(save_freq=100, save_path=str(tmp_path), name_prefix="mc")
    model = make_model("GridWorld4x3-v0", seed=0)
    model.learn(300, callback=callback)
    assert sorted(os.listdir(tmp_path)) == ["mc_100_steps.zip", "mc_200_steps.zip", "mc_300_steps.zip"]
    middle = MonteCarloControl.load(tmp_path / "mc_200_steps.zip")
    assert middle.num_timesteps == 200
    assert middle.visit_counts.sum() <= model.visit_counts.sum()


def test_stop_on_max_episodes():
    model = make_model("GridWorld4x3-v0", seed=0)
    model.learn(100_000, callback=StopTrainingOnMaxEpisodes(max_episodes=5))
    assert model._episode_num == 5
    assert len(model.ep_info_buffer) == 5
    assert model.num_timesteps == sum(ep["l"] for ep in model.ep_info_buffer)


def test_stop_on_reward_threshold_through_eval_callback():
    eval_env = Monitor(gym.make("GridWorld4x3-v0"))
    stop = StopTrainingOnRewardThreshold(reward_threshold=-1000.0)
    callback = EvalCallback(eval_env, eval_freq=50, n_eval_episodes=1, callback_on_new_best=stop)
    model = make_model("GridWorld4x3-v0", seed=0)
    model.learn(10_000, callback=callback)
    assert model.num_timesteps == 50


def test_log_every_n_timesteps_calls_dump_logs():
    writer = CountingWriter()
    model = make_model("GridWorld4x3-v0", seed=0)
    model.set_logger(Logger(folder=None, output_formats=[writer]))
    model.learn(1000, callback=LogEveryNTimesteps(n_steps=100), log_interval=None)
    assert len(writer.dumps) == 10
    assert all("time/fps" in d and "train/states_visited" in d for d in writer.dumps)
    assert [d["time/total_timesteps"] for d in writer.dumps] == list(range(100, 1001, 100))


@pytest.mark.filterwarnings("ignore:rich is experimental")
def test_progress_bar(monkeypatch, capsys):
    from stable_baselines3.common.callbacks import ProgressBarCallback

    bars = []  # the bar of every ProgressBarCallback that learn starts
    start = ProgressBarCallback._on_training_start

    def recording_start(callback: ProgressBarCallback) -> None:
        start(callback)
        bars.append(callback.pbar)

    monkeypatch.setattr(ProgressBarCallback, "_on_training_start", recording_start)
    model = make_model(GridWorldVecEnv(4, exploring_starts=True), seed=0)
    model.learn(400, progress_bar=True)
    assert model.num_timesteps == 400
    (bar,) = bars  # progress_bar=True added SB3's callback, once
    assert (bar.total, bar.n) == (400, 400)  # counted every step of the 4 envs, up to the whole budget
    drawn = capsys.readouterr().out
    assert "100%" in drawn and "400/400" in drawn  # rich drew the finished bar


def test_logger_records_csv(tmp_path):
    model = make_model("GridWorld4x3-v0", seed=0)
    model.set_logger(configure(str(tmp_path), ["csv"]))
    model.learn(20_000, log_interval=10)  # enough for several dumps whatever the first (looping) policies do
    lines = (tmp_path / "progress.csv").read_text().splitlines()
    header = lines[0].split(",")
    for key in (
        "rollout/ep_rew_mean",
        "rollout/ep_len_mean",
        "time/fps",
        "time/episodes",
        "train/states_visited",
        "train/policy_changes",
    ):
        assert key in header, key
    rows = [dict(zip(header, line.split(","), strict=True)) for line in lines[1:]]
    assert len(rows) >= 2
    episodes = [int(r["time/episodes"]) for r in rows]
    assert episodes == sorted(episodes) and all(e % 10 == 0 for e in episodes)
    visited = [int(r["train/states_visited"]) for r in rows]
    assert visited == sorted(visited) and 0 <= visited[0] and visited[-1] == 9  # all free cells of the 4x3 world
    assert all(float(r["rollout/ep_len_mean"]) >= 1 for r in rows)


def test_tensorboard_run_names(tmp_path):
    pytest.importorskip("tensorboard", reason="tensorboard is a test dependency: pip install -e '.[dev]'")
    model = make_model("GridWorld4x3-v0", tensorboard_log=str(tmp_path), seed=0)
    model.learn(200, log_interval=1)
    model.learn(200, log_interval=1)
    model.learn(200, log_interval=1, tb_log_name="custom")
    assert sorted(os.listdir(tmp_path)) == ["MonteCarloControl_1", "MonteCarloControl_2", "custom_1"]
    for run in os.listdir(tmp_path):
        assert any(f.startswith("events.out.tfevents") for f in os.listdir(tmp_path / run))


# --------------------------------------------------------------------------------- kinds of env
def test_dummy_vec_env():
    env = make_vec_env("GridWorld4x3-v0", n_envs=4, seed=0, env_kwargs={"exploring_starts": True})
    assert isinstance(env, DummyVecEnv)
    model = make_model(env, seed=0)
    model.learn(400)
    assert model.num_timesteps == 400
    assert model.visit_counts.sum() > 0


def test_subproc_vec_env():
    # SB3's default start method (forkserver here): the workers are fresh interpreters that never imported `envs`,
    # and the "envs:" id makes gym.make import it there.
    env = make_vec_env(
        "envs:GridWorld4x3-v0", n_envs=2, seed=0, env_kwargs={"exploring_starts": True}, vec_env_cls=SubprocVecEnv
    )
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", UserWarning)  # no "always starts in the same state" warning either
            model = make_model(env, seed=0)
            model.learn(4_000)  # past the 1000-step time limit of a looping first policy
        assert model.num_timesteps == 4_000
        assert model.visit_counts.sum() > 0
    finally:
        env.close()


@pytest.mark.parametrize(("env_id", "cut"), [("CliffWalking-v1", 100), ("Blackjack-v1", 1408)])
def test_subproc_vec_env_of_an_env_without_a_time_limit(env_id, cut):
    # Reading an attribute the workers' envs lack (a TimeLimit's _max_episode_steps, the grid worlds' layout or
    # exploring_starts) must not kill a worker: the "auto" cut of 2 steps per state applies instead.
    env = make_vec_env(env_id, n_envs=2, seed=0, vec_env_cls=SubprocVecEnv)
    try:
        model = make_model(env, exploring_starts=False, epsilon=0.1, seed=0)
        model.learn(2_000)
        assert model.num_timesteps == 2_000 and model._episode_cut == cut
        assert model.visit_counts.sum() > 0
    finally:
        env.close()


def test_grid_world_vec_env():
    model = make_model(GridWorldVecEnv(16, exploring_starts=True), seed=0)
    model.learn(16000)  # 1000 steps per env: the random initial policy loops until the time limit in some
    assert model.num_timesteps == 16000
    assert (model.visit_counts[FREE_4X3].sum(axis=1) > 0).all()
    assert model.visit_counts[[3, 5, 7]].sum() == 0  # terminals and the obstacle are never decision states


# ---------------------------------------------------------------------------------- save / load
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


def test_same_seed_same_tables_other_seed_different():
    def run(seed):
        return make_model("GridWorld4x3-v0", seed=seed).learn(3000).q_table.copy()

    a, b, c = run(3), run(3), run(4)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_set_env():
    model = make_model(GridWorldVecEnv(4, exploring_starts=True), seed=0)
    model.learn(400)
    model.set_env(GridWorldVecEnv(4, exploring_starts=True, seed=5))
    model.learn(200)
    assert model.num_timesteps == 200
    counts = model.visit_counts.sum()
    model.set_env(make_vec_env("GridWorld4x3-v0", n_envs=4, env_kwargs={"exploring_starts": True}))  # other kind
    model.learn(400)
    assert model.visit_counts.sum() > counts
    with pytest.raises(ValueError, match="space"):
        model.set_env(make_vec_env("FrozenLake-v1", n_envs=4))
    with pytest.raises(ValueError, match="space"):
        model.set_env(GridWorldVecEnv(4, rows=4, cols=4))


# --------------------------------------------------------------------------- hand-made worlds
def test_train_first_visit_vs_every_visit_by_hand():
    # One episode: (8, RIGHT, r=1), (9, LEFT, r=2), (8, RIGHT, r=4); gamma 0.5 gives G = 3, 4, 4.
    # A second episode of one step: (4, UP, r=-1); its padding must not touch (0, UP).
    batch = EpisodeBatch(
        states=np.array([[8, 4], [9, 0], [8, 0]]),
        actions=np.array([[RIGHT, UP], [LEFT, UP], [RIGHT, UP]]),
        rewards=np.array([[1.0, -1.0], [2.0, 0.0], [4.0, 0.0]]),
        valid=np.array([[True, True], [True, False], [True, False]]),
        lengths=np.array([3, 1]),
        envs=np.array([0, 1]),
    )
    first = start_from_up(make_model(GridWorldVecEnv(2), gamma=0.5, first_visit=True))
    first._train(batch)
    assert first.q_table[8, RIGHT] == 3.0 and first.visit_counts[8, RIGHT] == 1
    assert first.q_table[9, LEFT] == 4.0 and first.visit_counts[9, LEFT] == 1
    assert first.q_table[4, UP] == -1.0 and first.visit_counts[4, UP] == 1
    assert first.visit_counts.sum() == 3 and first.visit_counts[0].sum() == 0
    every = make_model(GridWorldVecEnv(2), gamma=0.5, first_visit=False)
    every._train(batch)
    assert every.q_table[8, RIGHT] == 3.5 and every.visit_counts[8, RIGHT] == 2
    assert every.q_table[9, LEFT] == 4.0 and every.visit_counts.sum() == 4
    # policy improvement in the touched states: 8 -> RIGHT, 9 -> LEFT, 4 -> away from UP (to the best untried)
    assert first.greedy_policy[8] == RIGHT and first.greedy_policy[9] == LEFT and first.greedy_policy[4] == RIGHT
    assert first.greedy_policy[0] == UP  # untouched


def one_step_batch(state: int, action: int, reward: float) -> EpisodeBatch:
    return EpisodeBatch(
        states=np.array([[state]]),
        actions=np.array([[action]]),
        rewards=np.array([[reward]]),
        valid=np.array([[True]]),
        lengths=np.array([1]),
        envs=np.array([0]),
    )


TIMES = (1, 2, 3, 4)


@pytest.mark.parametrize(
    "kwargs, expected",
    [
        ({"recency": 0}, 3.0),  # the plain mean of 1, 2, 3, 6
        # returns at episodes t = 1, 2, 3, 4 weigh tau**2, tau = t / (1 + t / H), H = 600 x 48 pairs / 2: ~1, 4, 9, 16
        ({"recency": 2}, float(np.average([1, 2, 3, 6], weights=[max(t / (1 + t / 14400), 1) ** 2 for t in TIMES]))),
        ({"alpha": 0.5}, 0.5 * 6 + 0.25 * 3 + 0.125 * 2 + 0.0625 * 1),
    ],
)
def test_averaging_modes_by_hand(kwargs, expected):
    model = make_model(GridWorldVecEnv(1), **kwargs)
    for episode, g in enumerate((1.0, 2.0, 3.0, 6.0), start=1):
        model._episodes_seen = episode
        model._train(one_step_batch(8, RIGHT, g))
    assert model.q_table[8, RIGHT] == pytest.approx(expected, abs=1e-12)
    assert model.visit_counts[8, RIGHT] == 4


def test_recency_weights_level_off_after_the_horizon():
    # Far past H = 600 episodes x 48 pairs / 10, returns weigh (almost) alike: the estimate becomes a plain mean.
    model = make_model(GridWorldVecEnv(1), recency=10)
    assert model.recency_in_use == 10
    for episode, g in zip((10**9, 2 * 10**9, 3 * 10**9), (1.0, 2.0, 6.0), strict=True):
        model._episodes_seen = episode
        model._train(one_step_batch(8, RIGHT, g))
    assert model.q_table[8, RIGHT] == pytest.approx(3.0, rel=1e-4)
    early = make_model(GridWorldVecEnv(1), recency=10)
    for episode, g in zip((1, 2, 3), (1.0, 2.0, 6.0), strict=True):
        early._episodes_seen = episode
        early._train(one_step_batch(8, RIGHT, g))
    assert early.q_table[8, RIGHT] == pytest.approx((1 + 2 * 2**10 + 6 * 3**10) / (1 + 2**10 + 3**10), rel=1e-2)


@pytest.mark.parametrize("pairs, expected", [(1, 3), (48, 3), (400, 5), (1408, 6), (3600, 7), (40_000, 9), (10**7, 10)])
def test_auto_recency_grows_with_the_state_action_pairs(pairs, expected):
    assert auto_recency(pairs) == expected


def test_recency_auto_is_the_default_and_resolved_from_the_env(tmp_path):
    small = make_model(GridWorldVecEnv(1))
    assert small.recency == "auto" and small.recency_in_use == 3 and small._clock.recency == 3
    layout = {"rows": 100, "cols": 100, "terminals": {(0, 99): 1.0}, "start": (99, 0)}
    big = make_model(GridWorldVecEnv(1, **layout))
    assert big.recency_in_use == 9 and big._clock.recency == 9
    assert big._clock_time() == pytest.approx(1.0 / (1.0 + 1.0 / (600 * 40_000 / 9)))
    big.learn(2000)
    big.save(tmp_path / "big.zip")
    loaded = MonteCarloControl.load(tmp_path / "big.zip", env=GridWorldVecEnv(1, **layout))
    assert loaded.recency == "auto" and loaded.recency_in_use == 9 and loaded._clock.recency == 9
    loaded.recency = 4  # set later, as RL Zoo's -params does: the next learn weighs with it
    loaded.learn(10, reset_num_timesteps=False)
    assert loaded._clock.recency == 4


@pytest.mark.parametrize("recency", ["fast", "AUTO", 2.5])
def test_recency_must_be_an_integer_or_auto(recency):
    with pytest.raises(ValueError, match=r"recency must be an integer from 0 .* to 20 or 'auto'"):
        make_model(GridWorldVecEnv(1), recency=recency)


def test_switch_margin():
    model = start_from_up(make_model(GridWorldVecEnv(1), switch_margin=1.0, recency=0))
    model._train(one_step_batch(8, RIGHT, 0.5))
    assert model.greedy_policy[8] == UP  # 0.5 better than UP's 0, not by more than the margin
    model._train(one_step_batch(8, LEFT, 3.0))
    assert model.greedy_policy[8] == LEFT
    plain = start_from_up(make_model(GridWorldVecEnv(1), switch_margin=0.0))
    plain._train(one_step_batch(8, RIGHT, 0.5))
    assert plain.greedy_policy[8] == RIGHT


# Episodes of the corridor with a 20-step limit, greedy from "UP everywhere", untried actions in the order
# UP > RIGHT > DOWN > LEFT (`start_from_up`):
#   1: (0, UP) x 20                 -> Q(0, UP) = -5 < the untried: 0 turns RIGHT
#   2: (0, RIGHT), (1, UP) x 19     -> Q(0, RIGHT) = -5: 0 turns DOWN; 1 turns RIGHT
#   3: (0, DOWN) x 20               -> 0 turns LEFT
#   4: (0, LEFT) x 20               -> all four Q(0, .) equal -5 (first visit): a tie, broken at random
# All four are cut by the time limit: learn(80) is exactly these four episodes.
FIRST_VISIT_COUNTS = {(0, UP): 1, (0, RIGHT): 1, (1, UP): 1, (0, DOWN): 1, (0, LEFT): 1}
EVERY_VISIT_COUNTS = {(0, UP): 20, (0, RIGHT): 1, (1, UP): 19, (0, DOWN): 20, (0, LEFT): 20}


def counts_as_dict(model: MonteCarloControl) -> dict:
    rows, cols = np.nonzero(model.visit_counts)
    return {(int(s), int(a)): int(model.visit_counts[s, a]) for s, a in zip(rows, cols, strict=True)}


@pytest.mark.parametrize("first_visit", [True, False])
def test_truncated_episodes_are_learnt_from(first_visit):
    env = corridor_env()
    model = make_model(env, exploring_starts=False, first_visit=first_visit, episodes_per_update=1, seed=0)
    start_from_up(model)
    assert model.learn_from_truncated is True  # the default
    model.learn(80)
    assert model._episode_num == 4
    assert counts_as_dict(model) == (FIRST_VISIT_COUNTS if first_visit else EVERY_VISIT_COUNTS)
    if first_visit:
        assert model.q_table[0].tolist() == [-5.0, -5.0, -5.0, -5.0]
        assert model.q_table[1, UP] == -4.75
    else:
        assert model.q_table[0].tolist() == [-2.625, -5.0, -2.625, -2.625]
        assert model.q_table[1, UP] == pytest.approx(-2.5)
        assert model.greedy_policy[0] in (UP, DOWN, LEFT)  # the three tied best
    assert model.greedy_policy[1] == RIGHT


def test_exact_ties_are_broken_at_random_and_reproducibly():
    # After the four corridor episodes all of Q(0, .) tie at -5: the tie is redrawn at every update of state 0,
    # from the algorithm's seeded generator.
    def tie_breaks(seed: int) -> list[int]:
        model = start_from_up(make_model(corridor_env(), exploring_starts=False, episodes_per_update=1, seed=seed))
        model.learn(80)
        picks = []
        for _ in range(40):
            model._train(one_step_batch(0, int(model.greedy_policy[0]), -5.0))  # keeps all four tied at -5
            picks.append(int(model.greedy_policy[0]))
        return picks

    picks = tie_breaks(0)
    assert set(picks) == {UP, RIGHT, DOWN, LEFT}  # every tied action gets its turn
    assert tie_breaks(0) == picks  # the same seed breaks the ties alike
    assert tie_breaks(1) != picks


def test_initial_greedy_policy_is_random_and_seeded():
    first = make_model(GridWorldVecEnv(1, rows=6, cols=6, terminals={(0, 5): 1.0}), seed=3).greedy_policy.copy()
    again = make_model(GridWorldVecEnv(1, rows=6, cols=6, terminals={(0, 5): 1.0}), seed=3).greedy_policy
    other = make_model(GridWorldVecEnv(1, rows=6, cols=6, terminals={(0, 5): 1.0}), seed=4).greedy_policy
    np.testing.assert_array_equal(first, again)
    assert not np.array_equal(first, other)
    assert set(first.tolist()) == {UP, RIGHT, DOWN, LEFT}  # no action favoured before any return


def test_truncated_episodes_are_ignored_when_asked():
    model = make_model(corridor_env(), exploring_starts=False, learn_from_truncated=False, episodes_per_update=1)
    start_from_up(model)
    model.learn(100)
    assert model._episode_num == 5
    assert model.visit_counts.sum() == 0
    assert not model.visit_counts.any()
    assert model.greedy_policy.tolist() == [UP, UP, UP]


def test_terminated_episodes_count_even_without_learning_from_truncated():
    # The same corridor with exploring starts: some episodes reach the +1 cell and are learnt from.
    env = gym.make("GridWorld-v0", max_episode_steps=20, exploring_starts=True, **CORRIDOR)
    model = make_model(env, exploring_starts=True, learn_from_truncated=False, seed=0)
    model.learn(400)
    assert model.visit_counts.sum() > 0
    assert model.q_table[1, RIGHT] == 1.0  # every return of (1, RIGHT) is the terminal's +1


def test_env_without_time_limit_does_not_hang():
    env = GridWorldEnv(**CORRIDOR)  # no TimeLimit: the greedy "UP" loops forever
    model = start_from_up(make_model(env, exploring_starts=False, epsilon=0.0, max_episode_steps=50))
    with pytest.warns(UserWarning, match="without ending") as record:
        model.learn(300)
    assert sum("without ending" in str(w.message) for w in record) == 1
    assert model.num_timesteps == 300
    assert model.visit_counts.sum() > 0
    assert model.visit_counts[0, UP] == 1  # the first 50 steps, learnt from as one truncated episode
    assert model.q_table[0, UP] == pytest.approx(-0.25 * 50)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        model.learn(300, reset_num_timesteps=False)  # warned once per model, not per learn()


# ------------------------------------------------------------------------- exploring-starts warning
def test_warns_once_when_the_env_always_starts_in_the_same_state():
    model = make_model(gym.make("FrozenLake-v1"), exploring_starts=True, seed=0)
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        model.learn(200)
        model.learn(200)
    messages = [str(w.message) for w in record if "same state" in str(w.message)]
    assert len(messages) == 1
    assert "ExploringStarts" in messages[0]


@pytest.mark.parametrize(
    "env_factory",
    [
        lambda: "FrozenLake-v1",  # the id gets the ExploringStarts wrapper
        lambda: ExploringStarts(gym.make("FrozenLake-v1")),
        lambda: GridWorldVecEnv(2, exploring_starts=True),
    ],
    ids=["id", "wrapper", "grid-vec-env"],
)
def test_no_warning_when_starts_are_random(env_factory):
    model = make_model(env_factory(), exploring_starts=True, seed=0)
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        model.learn(200)
    assert not [w for w in record if "same state" in str(w.message)]


def test_no_warning_without_exploring_starts():
    model = make_model(gym.make("FrozenLake-v1"), exploring_starts=False, epsilon=0.1, seed=0)
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        model.learn(200)
    assert not [w for w in record if "same state" in str(w.message)]


def test_id_with_exploring_starts_uses_the_wrapper():
    model = make_model("FrozenLake-v1", exploring_starts=True)
    assert model.env.env_is_wrapped(ExploringStarts) == [True]
    plain = make_model("FrozenLake-v1", exploring_starts=False, epsilon=0.1)
    assert plain.env.env_is_wrapped(ExploringStarts) == [False]


# ---------------------------------------------------------------------------------- convergence
@pytest.fixture(scope="module")
def converged_4x3() -> MonteCarloControl:
    model = make_model(GridWorldVecEnv(64, seed=0, exploring_starts=True), gamma=0.999, seed=0)
    return model.learn(1_500_000)


def test_4x3_reaches_the_optimal_policy(converged_4x3):
    optimal = dp.value_iteration(GridWorldEnv(), gamma=0.999)
    assert optimal.policy[FREE_4X3].tolist() == [1, 1, 1, 0, 0, 0, 3, 3, 3]  # > > > / ^ ^ / ^ < < <
    np.testing.assert_array_equal(converged_4x3.greedy_policy[FREE_4X3], optimal.policy[FREE_4X3])
    # the greedy actions' Q estimates are close to Q*
    greedy_q = converged_4x3.q_table[FREE_4X3, converged_4x3.greedy_policy[FREE_4X3]]
    np.testing.assert_allclose(greedy_q, optimal.V[FREE_4X3], atol=0.05)


@pytest.mark.filterwarnings("ignore:Evaluation environment is not wrapped")  # GridWorldVecEnv reports episodes
def test_evaluate_policy_after_convergence(converged_4x3):
    eval_env = Monitor(gym.make("GridWorld4x3-v0"))
    eval_env.reset(seed=0)
    mean, std = evaluate_policy(converged_4x3, eval_env, n_eval_episodes=200, deterministic=True)
    assert mean > 0.6  # the optimal policy's expected return from the start is 0.745
    vec_mean, _ = evaluate_policy(converged_4x3, GridWorldVecEnv(8, seed=1), n_eval_episodes=200)
    assert vec_mean > 0.6


def test_frozen_lake_converges():
    # Exploring starts alone are slow here (gamma = 1, long episodes, ties at state 0); a little epsilon helps.
    env = make_vec_env("FrozenLake-v1", n_envs=32, seed=1, wrapper_class=ExploringStarts)
    model = make_model(env, gamma=1.0, epsilon=0.1, seed=1)
    model.learn(200_000)
    base = gym.make("FrozenLake-v1").unwrapped
    optimum = dp.value_iteration(base, gamma=1.0).V[0]
    assert optimum == pytest.approx(0.8235, abs=1e-4)
    value = dp.policy_evaluation(base, model.greedy_policy, gamma=1.0)[0]
    assert value > optimum - 0.05


def test_blackjack_exploring_starts_give_a_policy_good_on_the_env_s_own_deal():
    # Exploring starts over every hand the player can face (hard 4-21, soft 12-21): the greedy policy is judged
    # exactly on Blackjack-v1's own deal and rules (sab=True, as gym.make has it), where a policy that never saw
    # the hands of 4-11 would stick on them and lose about 0.135 a hand.
    model = make_model(BlackjackVecEnv(512, seed=0, exploring_starts=True), gamma=1.0, seed=0)
    model.learn(1_000_000)
    optimum = bm.policy_start_value(bm.FIGURE_5_2_POLICY, bm.Rules(sab=True))
    assert optimum == pytest.approx(-0.0431, abs=1e-4)
    learned = bm.policy_start_value(model.greedy_policy, bm.Rules(sab=True))
    assert learned > optimum - 0.01  # measured: within 0.002 on seeds 0-4
    assert bm.figure_5_2_agreement(model.greedy_policy) >= 0.9  # Sutton & Barto's Figure 5.2; measured 0.97-0.99
    hands = [bm.state_index(*hand) for hand in bm.reachable_states()]
    assert model.visited[hands].all()
    # Q(stick) does not depend on the policy: it matches the exact values closely on average
    exact = dp.policy_iteration(bm.blackjack_tabular_model()).Q
    errors = model.q_table[hands, bm.STICK] - exact[hands, bm.STICK]
    assert abs(np.mean(errors)) < 0.02 and np.max(np.abs(errors)) < 0.2


def test_blackjack_real_env_covers_every_hand():
    model = make_model("Blackjack-v1", gamma=1.0, seed=0)  # the id gets ExploringStarts
    assert model.env.env_is_wrapped(ExploringStarts) == [True]
    model.learn(20_000)
    hands = [bm.state_index(*hand) for hand in bm.reachable_states()]
    assert model.visited[hands].all()  # all 280 hands were played, the low sums 4-11 included
    assert model.visit_counts.sum() == model.visit_counts[hands].sum()  # and nothing that cannot occur
    # 20k steps already beat the policy that never saw the low sums (-0.135), measured -0.066 to -0.081
    assert bm.policy_start_value(model.greedy_policy, bm.Rules(sab=True)) > -0.11
    exact = dp.policy_iteration(bm.blackjack_tabular_model()).Q
    seen = [s for s in hands if model.visit_counts[s, bm.STICK]]
    errors = model.q_table[seen, bm.STICK] - exact[seen, bm.STICK]
    assert abs(np.average(errors, weights=model.visit_counts[seen, bm.STICK])) < 0.05  # real env = exact model
    assert np.all(model.greedy_policy[[bm.state_index(21, d, a) for d in range(1, 11) for a in (0, 1)]] == 0)


def test_states_never_visited_are_visible_and_predict_says_so_once():
    model = make_model(gym.make("FrozenLake-v1"), exploring_starts=False, epsilon=0.0, seed=0)
    assert not model.visited.any()
    model.learn(300)
    visited = model.visited
    assert visited.shape == (16,) and visited.dtype == np.bool_
    np.testing.assert_array_equal(visited, model.visit_counts.sum(axis=1) > 0)
    unvisited = int(np.flatnonzero(~visited)[0])
    expected = rf"state {unvisited} \(index {unvisited}\), which training never visited"
    with pytest.warns(UserWarning, match=expected) as record:
        action, _ = model.predict(unvisited, deterministic=True)
    assert action == model.greedy_policy[unvisited]  # it still answers, with the greedy table's guess
    assert "model.visited" in str(record[0].message)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        model.predict(np.flatnonzero(~visited), deterministic=True)  # once per model
    fresh = make_model(gym.make("FrozenLake-v1"), exploring_starts=False, epsilon=0.1, seed=0)
    fresh.learn(2_000)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        fresh.predict(np.flatnonzero(fresh.visited), deterministic=True)  # visited states: no warning


# ------------------------------------------------------------------------------ when learning happens
class FlushRecorder(MonteCarloControl):
    """Records (pending episodes, their steps, step of the log, step due) at every update."""

    def _flush(self) -> None:
        log = self._log
        if log is not None and log.n_pending:
            self.flushes.append((log.n_pending, log.pending_steps, log.t, log.due))
        super()._flush()


def updates(n_envs: int, steps: int, **kwargs) -> list[tuple[int, int, int, int | None]]:
    """The updates of a run from scratch on an open 10x10 grid (early on its greedy policies loop for long)."""
    world = {"rows": 10, "cols": 10, "terminals": {(0, 9): 1.0}, "start": (9, 0), "step_reward": -0.04}
    env = GridWorldVecEnv(n_envs, seed=0, exploring_starts=True, **world)
    model = FlushRecorder("TabularPolicy", env, seed=0, **kwargs)
    model.flushes = []
    model.learn(steps)
    return model.flushes[:-1]  # the last is the flush at the end of learn, whatever its size


def test_up_to_64_envs_learning_waits_for_16_episodes_or_1024_steps():
    flushes = updates(64, 1_000_000)
    assert all(episodes >= 16 or steps >= 1024 for episodes, steps, _, _ in flushes)
    assert all(due is None for *_, due in flushes)
    assert any(episodes < 16 for episodes, *_ in flushes), "the step limit never applied: the test shows nothing"
    assert any(steps < 1024 for _, steps, *_ in flushes), "the episode count never applied: the test shows nothing"


def test_with_more_envs_learning_waits_for_a_quarter_of_them_or_a_quarter_of_an_episode():
    flushes = updates(256, 1_000_000)
    by_count = [f for f in flushes if f[0] >= 64]
    by_wait = [f for f in flushes if f[0] < 64]
    assert by_count and by_wait, "one of the two limits never applied: the test shows nothing"
    assert all(t == due for _, _, t, due in by_wait), "an update came later or earlier than the wait allows"
    assert all(due is None or t <= due for _, _, t, due in by_count)  # at due: both limits on the same step
    # updates that waited for 64 episodes although these held far more than 1024 steps: no step limit
    assert any(steps > 4 * 1024 for _, steps, _, _ in by_count)


def test_an_explicit_episodes_per_update_is_kept_with_many_envs():
    flushes = updates(256, 300_000, episodes_per_update=8)
    assert min(episodes for episodes, *_ in flushes) >= 8
    assert any(episodes < 64 for episodes, *_ in flushes) and all(due is None for *_, due in flushes)


def test_the_wait_is_a_quarter_of_the_first_pending_episodes_mean_length():
    log = EpisodeLog(3)
    log.wait_fraction = 0.25
    for _ in range(10):
        log.append(np.zeros(3, dtype=np.int64), np.zeros(3, dtype=np.int32), np.zeros(3, dtype=np.float32))
    log.start[:] = [0, 2, 4]  # episodes of 10, 8 and 6 steps so far
    log.end(np.array([0, 1]), np.zeros(2, dtype=bool))  # mean length 9: due after int(2.25) = 2 steps
    assert log.due == 12
    log.end(np.array([2]), np.zeros(1, dtype=bool))  # a later episode does not move it
    assert log.due == 12
    log.pop_pending()
    assert log.due is None
    log.end(np.array([0]), np.zeros(1, dtype=bool))  # an episode of no steps still waits one step
    assert log.due == 11


@pytest.mark.parametrize(
    "episodes_per_update, n_envs, rule",
    [
        (None, 1, (16, 1024, None)),
        (None, 64, (16, 1024, None)),
        (None, 100, (25, None, 0.25)),
        (None, 256, (64, None, 0.25)),
        (None, 4096, (64, None, 0.25)),
        (1, 256, (1, None, None)),
        (500, 8, (500, None, None)),
    ],
)
def test_update_rule(episodes_per_update, n_envs, rule):
    assert update_rule(episodes_per_update, n_envs) == rule
