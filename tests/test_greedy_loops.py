"""MonteCarloControl's cut_loops: in a deterministic env, a greedy episode that comes back to a state is ended
there, with the returns its loop would have earned until the time limit.

Taxi-v4 (time limit 200, reward -1 a step, -10 for a wrong pick-up or drop-off, +20 for the delivery) and
CliffWalking-v1 (no time limit: the "auto" cut of 100 steps; -1 a step, -100 for the cliff) are deterministic by
their model P. With one env and an update after every episode, the policy is fixed within each episode, so every
episode learnt from can be stepped again through P, from its start and first action with the greedy policy of
its update, to the limit: its returns must be the ones learnt, bit for bit.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import SubprocVecEnv, VecMonitor

from sb3_mc import MonteCarloControl
from sb3_mc.common.episode_log import EpisodeBatch
from sb3_mc.common.exploring_starts import make_env
from sb3_mc.common.returns import discounted_returns, first_visit_mask
from sb3_mc.mc_control.greedy_loops import is_deterministic, loop_tail

LIMITS = {"Taxi-v4": 200, "CliffWalking-v1": 100}


class StopAfterEpisodes(BaseCallback):
    """Stop learning once the model has seen `episodes` episodes."""

    def __init__(self, episodes: int) -> None:
        super().__init__()
        self.episodes = episodes

    def _on_step(self) -> bool:
        return self.model._episodes_seen < self.episodes


class Recording(MonteCarloControl):
    """MonteCarloControl that keeps every batch it learns from, with the greedy policy that acted in it."""

    def _train(self, batch: EpisodeBatch) -> None:
        self.batches = [*getattr(self, "batches", []), (batch, self._greedy.copy())]
        super()._train(batch)


def trained(env_id: str, cut_loops: bool, episodes: int, **kwargs) -> Recording:
    env = make_vec_env(lambda: make_env(env_id, exploring_starts=True), n_envs=1, seed=11)
    model = Recording("TabularPolicy", env, cut_loops=cut_loops, episodes_per_update=1, seed=5, **kwargs)
    model.learn(1_000_000, callback=StopAfterEpisodes(episodes))
    return model


def stepped_to_the_end(P, state: int, action: int, greedy: np.ndarray, limit: int) -> tuple[list, list, list]:
    """The episode from (state, action), greedy after it, stepped through the model to its end or the limit."""
    states, actions, rewards = [], [], []
    for _ in range(limit):
        [(_, next_state, reward, terminated)] = P[state][action]
        states.append(state), actions.append(action), rewards.append(reward)
        if terminated:
            break
        state = next_state
        action = int(greedy[state])
    return states, actions, rewards


def first_visit_returns(states, actions, returns) -> dict[tuple[int, int], float]:
    out: dict[tuple[int, int], float] = {}
    for s, a, g in zip(states, actions, returns, strict=True):
        out.setdefault((int(s), int(a)), float(g))
    return out


@pytest.mark.parametrize("env_id, episodes", [("Taxi-v4", 250), ("CliffWalking-v1", 300)])
def test_every_return_learnt_is_the_one_stepping_to_the_limit_gives(env_id, episodes):
    model = trained(env_id, cut_loops=True, episodes=episodes)
    P, limit = gym.make(env_id).unwrapped.P, LIMITS[env_id]
    cut, logged = 0, []
    for batch, greedy in model.batches:
        assert batch.lengths.size == 1
        length = int(batch.lengths[0])
        states, actions = batch.states[:length, 0], batch.actions[:length, 0]
        full = stepped_to_the_end(P, int(states[0]), int(actions[0]), greedy, limit)
        assert full[0][:length] == states.tolist() and full[1][:length] == actions.tolist()
        cut += len(full[0]) > length
        logged.append((round(sum(full[2]), 6), len(full[0])))
        learnt = discounted_returns(batch.rewards, 1.0)[:length, 0]
        first = first_visit_mask(states[:, None] * 6 + actions[:, None], np.ones((length, 1), dtype=bool))[:, 0]
        expected = first_visit_returns(*full[:2], np.cumsum(full[2][::-1])[::-1])
        assert first_visit_returns(states[first], actions[first], learnt[first]) == {
            pair: expected[pair] for pair in zip(states[first].tolist(), actions[first].tolist(), strict=True)
        }
    assert cut > episodes // 3  # loops were cut, and they are most of the episodes early on
    assert model.num_timesteps < 20 * episodes  # a few steps each instead of up to the limit
    # the logs count each episode as the env's Monitor would have: a cut loop with its reward and length at the limit
    assert [(e["r"], e["l"]) for e in model.ep_info_buffer] == logged[-100:]


@pytest.mark.parametrize(
    "kwargs, env",
    [
        ({"cut_loops": False}, "Taxi-v4"),
        ({"epsilon": 0.1}, "Taxi-v4"),  # the rest of a loop is not certain
        ({"first_visit": False}, "Taxi-v4"),  # every visit of the loop would count
        ({}, "FrozenLake-v1"),  # slippery: not deterministic
        ({}, "VecMonitor"),  # it keeps its own episode sums, which a reset of one env would mix up
    ],
)
def test_loops_are_stepped_where_their_rest_is_not_known(kwargs, env):
    if env == "VecMonitor":
        vec = VecMonitor(make_vec_env(lambda: make_env("Taxi-v4", exploring_starts=True), n_envs=1, seed=11))
    else:
        vec = make_vec_env(lambda: make_env(env, exploring_starts=True), n_envs=1, seed=11)
    model = MonteCarloControl("TabularPolicy", vec, seed=5, **kwargs)
    model.learn(400)
    assert model._loops is None
    if env == "Taxi-v4":  # nothing cut: every episode that ended ran to the limit or to the delivery
        assert all(e["l"] == 200 or e["r"] > -200 for e in model.ep_info_buffer)
        assert model._episodes_seen <= 2


def test_is_deterministic_reads_the_model():
    assert is_deterministic(gym.make("Taxi-v4").unwrapped.P, 500)
    assert is_deterministic(gym.make("FrozenLake-v1", is_slippery=False).unwrapped.P, 16)
    assert not is_deterministic(gym.make("FrozenLake-v1").unwrapped.P, 16)  # three outcomes a move
    assert not is_deterministic(gym.make("Taxi-v4").unwrapped.P, 501)  # not the env's states
    assert not is_deterministic(None, 500)
    assert not is_deterministic({0: {0: [(0.5, 0, 0.0, False), (0.5, 0, 1.0, False)]}}, 1)


def test_loop_tail_repeats_the_loop_to_the_limit():
    # a loop of rewards (-1, -10) for 5 more steps: -1 -10 -1 -10 -1
    assert loop_tail(np.array([-1.0, -10.0]), 5, 1.0) == -23.0
    assert loop_tail(np.array([-1.0, -10.0]), 5, 0.5) == pytest.approx(-1 - 5 - 0.25 - 1.25 - 0.0625)
    assert loop_tail(np.array([-1.0]), 0, 1.0) == 0.0


def test_loops_are_cut_in_a_subproc_vec_env():
    """The model P is read across the process boundary and the envs are reset in their workers."""
    vec = make_vec_env(
        lambda: make_env("Taxi-v4", exploring_starts=True),
        n_envs=2,
        seed=11,
        vec_env_cls=SubprocVecEnv,
        vec_env_kwargs={"start_method": "fork"},
    )
    try:
        model = MonteCarloControl("TabularPolicy", vec, seed=5)
        model.learn(4000)
    finally:
        vec.close()
    assert model._loops is not None
    assert model._episodes_seen > 100  # stepped to the limit, 4,000 steps would end at most 20 loops
    assert 200 in [e["l"] for e in model.ep_info_buffer]
