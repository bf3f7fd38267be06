"""The native VecEnvs' infos, built when read, and the learn loop's episode statistics, read from arrays."""

from __future__ import annotations

import copy
import pickle
from collections import deque

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from envs import BlackjackVecEnv, GridWorldVecEnv
from envs.running_info import RUNNING_INFO
from envs.step_infos import FinishedEpisodes, StepInfos
from sb3_mc import MonteCarloControl
from sb3_mc.common.episode_infos import EpisodeInfoBuffer


def step_until_one_finishes(venv, rng):
    while True:
        _, _, dones, infos = venv.step(rng.integers(0, 4, venv.num_envs))
        if dones.any():
            return dones, infos


def test_a_step_s_infos_are_built_when_read_and_say_what_the_arrays_say():
    venv = GridWorldVecEnv(64, seed=0, exploring_starts=True)
    venv.reset()
    dones, infos = step_until_one_finishes(venv, np.random.default_rng(0))
    assert isinstance(infos, StepInfos) and not infos.built
    finished = infos.finished
    np.testing.assert_array_equal(finished.envs, np.flatnonzero(dones))
    i = int(finished.envs[0])
    info = infos[i]  # the first read builds every finished copy's dict
    assert infos.built
    assert info == {
        "TimeLimit.truncated": False,
        "terminal_observation": int(finished.last_observations[0]),
        "episode": {"r": round(float(finished.returns[0]), 6), "l": int(finished.lengths[0]), "t": finished.seconds},
    }
    assert info["terminal_observation"] in (3, 7)  # the 4x3 world's terminals
    running = [k for k in range(64) if not dones[k]]
    assert all(infos[k] is RUNNING_INFO for k in running)
    assert [type(x) for x in infos] == [dict if dones[k] else type(RUNNING_INFO) for k in range(64)]


def test_every_way_of_reading_the_list_sees_the_built_dicts():
    rng = np.random.default_rng(1)
    venvs = [GridWorldVecEnv(32, seed=1, exploring_starts=True) for _ in range(6)]
    readers = [list, copy.copy, copy.deepcopy, lambda x: pickle.loads(pickle.dumps(x)), lambda x: x[:], reversed]
    for venv, read in zip(venvs, readers, strict=True):
        venv.reset()
        dones, infos = step_until_one_finishes(venv, rng)
        got = list(read(infos))
        if read is reversed:
            got.reverse()
        assert all("episode" in got[k] for k in np.flatnonzero(dones)), read


def test_blackjack_infos_carry_the_last_hand_as_a_tuple():
    venv = BlackjackVecEnv(16, seed=0)
    venv.reset()
    _, rewards, dones, infos = venv.step(np.zeros(16, dtype=np.int64))  # every table sticks: every hand ends
    assert dones.all() and not infos.built
    for k in range(16):
        info = infos[k]
        player, dealer, usable = info["terminal_observation"]
        assert 4 <= player <= 21 and 1 <= dealer <= 10 and usable in (0, 1)
        assert info["episode"]["r"] == float(rewards[k]) and info["episode"]["l"] == 1


class KeepEpisodes(BaseCallback):
    """Reads every step's infos after the learn loop has (which builds them), keeping the finished episodes."""

    def __init__(self) -> None:
        super().__init__()
        self.episodes: list[dict] = []

    def _on_step(self) -> bool:
        infos, dones = self.locals["infos"], self.locals["dones"]
        self.episodes += [infos[k]["episode"] for k in np.flatnonzero(dones)]
        return True


def test_learn_keeps_the_last_100_episodes_exactly_as_their_infos_report_them():
    model = MonteCarloControl("TabularPolicy", GridWorldVecEnv(256, seed=2, exploring_starts=True), seed=2)
    keep = KeepEpisodes()
    model.learn(256 * 40, callback=keep)
    assert isinstance(model.ep_info_buffer, EpisodeInfoBuffer)
    assert len(keep.episodes) == model._episode_num > 100
    assert list(model.ep_info_buffer) == keep.episodes[-100:]
    model.learn(256 * 3, callback=KeepEpisodes(), reset_num_timesteps=False)  # goes on in the same buffer
    assert len(model.ep_info_buffer) == 100


def finished(n: int, first_return: float) -> FinishedEpisodes:
    return FinishedEpisodes(
        envs=np.arange(n),
        last_observations=np.zeros(n, dtype=np.int64),
        truncated=np.zeros(n, dtype=bool),
        returns=first_return + np.arange(n, dtype=np.float64),
        lengths=np.ones(n, dtype=np.int64),
        seconds=1.5,
    )


def test_the_buffer_is_a_deque_of_the_last_maxlen_episodes_in_the_order_they_came():
    buffer = EpisodeInfoBuffer([{"r": -1.0, "l": 1, "t": 0.0}], maxlen=5)
    buffer.add(finished(2, 0.0))
    buffer.append({"r": 10.0, "l": 1, "t": 2.0})
    assert [ep["r"] for ep in buffer] == [-1.0, 0.0, 1.0, 10.0]
    buffer.add(finished(3, 20.0))
    buffer.add(finished(2, 30.0))
    assert len(buffer) == 5 and isinstance(buffer, deque)
    assert [ep["r"] for ep in buffer] == [20.0, 21.0, 22.0, 30.0, 31.0]
    buffer.add(finished(12, 100.0))  # more than maxlen at once: only its last 5
    assert [ep["r"] for ep in buffer] == [107.0, 108.0, 109.0, 110.0, 111.0]
    buffer.clear()
    assert len(buffer) == 0 and not buffer
