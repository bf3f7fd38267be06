"""`sb3_mc.MonteCarloControl` as a Stable-Baselines3 algorithm: the learn loop, callbacks, logger, progress bar,
TensorBoard, kinds of VecEnv, seeding and set_env (worlds: see mc_control_helpers.py)."""

from __future__ import annotations

import os
import warnings

import gymnasium as gym
import numpy as np
import pytest
from mc_control_helpers import FREE_4X3, UP, corridor_env, make_model, start_from_up
from stable_baselines3.common.callbacks import (
    BaseCallback,
    CheckpointCallback,
    EvalCallback,
    LogEveryNTimesteps,
    StopTrainingOnMaxEpisodes,
    StopTrainingOnRewardThreshold,
)
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.logger import KVWriter, Logger, configure
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

from envs import GridWorldVecEnv
from sb3_mc import MonteCarloControl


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
