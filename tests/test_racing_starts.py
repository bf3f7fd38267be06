"""MonteCarloControl's racing exploring starts (start_rule="racing"), GridWorldVecEnv.place and place_start."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from mc_control_helpers import FREE_4X3
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecCheckNan, VecMonitor

from envs import GridWorldVecEnv
from sb3_mc import ExploringStarts, MonteCarloControl
from sb3_mc.common.hyperparameters import HyperparameterError
from sb3_mc.common.start_placement import start_placer
from sb3_mc.mc_control.racing_starts import UNIFORM_SHARE, WARM_UP_PER_PAIR, RacingStarts

GAMMA = 0.999
UP, RIGHT, DOWN, LEFT = 0, 1, 2, 3


def model(rule: str, n_envs: int = 64, seed: int = 0, **kwargs) -> MonteCarloControl:
    env = GridWorldVecEnv(n_envs, seed=seed, exploring_starts=True)
    return MonteCarloControl("TabularPolicy", env, gamma=GAMMA, seed=seed, start_rule=rule, **kwargs)


def test_place_moves_the_copies_and_refuses_a_cell_that_is_not_a_start_before_moving_any():
    env = GridWorldVecEnv(4, seed=0, exploring_starts=True)
    env.reset()
    np.testing.assert_array_equal(env.placeable_starts(), FREE_4X3)
    observations = env.place(np.array([0, 2]), np.array([0, 11]))
    assert observations[0] == 0 and observations[2] == 11
    before = env.get_attr("s")
    with pytest.raises(ValueError, match=r"start state 3 is not a free, non-terminal cell index; allowed: \[0, 1"):
        env.place(np.array([1, 3]), np.array([4, 3]))  # 3 is a terminal: copy 1 is not moved either
    assert env.get_attr("s") == before
    with pytest.raises(ValueError, match="place: 2 copies but 1 starts"):
        env.place(np.array([1, 3]), np.array([4]))


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"start_rule": "adaptive"}, r"start_rule must be 'uniform' or 'racing', got 'adaptive'"),
        ({"start_rule": "racing", "exploring_starts": False}, r"start_rule='racing' chooses where exploring starts"),
    ],
)
def test_a_bad_start_rule_is_refused_at_construction(kwargs, message):
    with pytest.raises(HyperparameterError, match=message):
        MonteCarloControl("TabularPolicy", GridWorldVecEnv(4, seed=0, exploring_starts=True), **kwargs)


def test_during_its_warm_up_racing_learns_exactly_what_uniform_starts_learn():
    warm_up = WARM_UP_PER_PAIR * len(FREE_4X3) * 4
    uniform, racing = model("uniform"), model("racing")
    for m in (uniform, racing):
        m.learn(20_000)  # about 3,300 episodes: fewer than the warm-up
    assert racing._episode_num < warm_up
    np.testing.assert_array_equal(racing.q_table, uniform.q_table)
    np.testing.assert_array_equal(racing.visit_counts, uniform.visit_counts)
    assert isinstance(racing._racing, RacingStarts) and racing._racing.counts.sum() == uniform.visit_counts.sum()


def test_after_its_warm_up_racing_gives_the_close_races_more_starts():
    # The close races of the 4x3 world at gamma 0.999: UP against LEFT in cell 6, (1, 2), beside the -1, and LEFT
    # against DOWN in cell 11, (2, 3), below it. Uniform starts give every non-greedy pair about the same number of
    # episodes; racing gives those several times as many, and the pairs far below their greedy action fewer.
    counts = {}
    for rule in ("uniform", "racing"):
        m = model(rule)
        m.learn(300_000)
        counts[rule] = m.visit_counts.copy()
    uniform, racing = counts["uniform"], counts["racing"]
    assert racing[6, LEFT] > 3 * uniform[6, LEFT] and racing[11, DOWN] > 3 * uniform[11, DOWN]
    assert np.all(racing[0, [UP, DOWN, LEFT]] < 0.75 * uniform[0, [UP, DOWN, LEFT]])  # RIGHT is greedy in cell 0


def test_every_start_pair_keeps_a_share_of_the_starts():
    racing = RacingStarts(12, 4, np.array(FREE_4X3))
    rng = np.random.default_rng(0)
    q = np.zeros((12, 4))
    q[:, 0] = 1.0  # UP best everywhere by far: the races of the other actions look settled
    racing.record(np.arange(48).repeat(50), np.tile(np.linspace(-0.1, 0.1, 50), 48))
    states, actions = racing.choose(20_000, q, np.zeros(12, dtype=np.int64), rng)
    pairs = set(zip(states.tolist(), actions.tolist(), strict=True))
    assert pairs == {(s, a) for s in FREE_4X3 for a in range(4)}  # the uniform share reaches every pair
    assert abs(np.mean(actions == 0) - UNIFORM_SHARE / 4) < 0.01  # greedy pairs start only from the uniform share


def two_races() -> tuple[RacingStarts, np.ndarray, np.ndarray]:
    """Two start states of two actions each, action 0 greedy in both: the race of state 0 (0.1 behind, z 0.71)
    is closer than that of state 1 (0.12 behind, z 0.85); every pair has 100 returns of variance 1."""
    racing = RacingStarts(2, 2, np.array([0, 1]))
    racing.record(np.arange(4).repeat(100), np.tile([-1.0, 1.0], 200))
    q = np.array([[1.0, 0.9], [1.0, 0.88]])
    return racing, q, np.zeros(2, dtype=np.int64)


def test_racing_starts_go_to_the_closest_race_unless_its_episodes_in_flight_make_another_closer():
    # 100 starts: state 0's race stays the closer for its first 158 starts; with 10,000 of its episodes running
    # its z is 0.99, and state 1's race takes every racing start (its z reaches 0.99 after 120)
    racing, q, greedy = two_races()
    rng = np.random.default_rng(0)
    states, actions = racing.choose(100, q, greedy, rng)
    assert np.sum((states == 1) & (actions == 1)) < 25  # the uniform share's only: about 9
    running = 10_000
    racing.started(np.arange(running), np.zeros(running, dtype=np.int64), np.ones(running, dtype=np.int64), running)
    states, actions = racing.choose(100, q, greedy, rng)
    assert np.sum((states == 1) & (actions == 1)) > 55  # about 65 racing starts and 9 uniform ones


def test_the_starts_until_the_next_update_are_handed_out_in_order_from_one_block():
    # a block (here 128: four times the 32 asked) is allotted anew when it runs out, or after an update once half
    # of it is used
    def taken(versions: list[int], count: int = 32) -> list[list[int]]:
        racing, q, greedy = two_races()
        rng = np.random.default_rng(1)
        chunks = []
        for version in versions:
            states, actions = racing.choose(count, q, greedy, rng, version)
            chunks.append((states * 2 + actions).tolist())
        return chunks

    one_block = taken([1, 1, 1, 1])
    assert taken([1, 2]) == one_block[:2]  # an update after a quarter of the block: it goes on
    after_half = taken([1, 1, 2, 2])
    assert after_half[:2] == one_block[:2] and after_half[2] != one_block[2]  # a new block, from new draws


def test_a_racing_record_saved_before_the_blocks_loads_and_chooses():
    # saved before the starts came in blocks: its own count of the episodes in flight, no block, and (older
    # still) no cached variances or races
    racing, q, greedy = two_races()
    state = {k: v for k, v in racing.__dict__.items() if not k.startswith(("_block", "_spread", "_races"))}
    state["in_flight"] = np.zeros(4)
    loaded = RacingStarts.__new__(RacingStarts)
    loaded.__setstate__(state)
    states, actions = loaded.choose(8, q, greedy, np.random.default_rng(0), version=3)
    assert states.size == 8 and loaded._block_used == 8 and "in_flight" not in loaded.__dict__


def grid_worlds(n: int, wrapped: bool) -> list:
    """Makers of 4x3 worlds with exploring starts: the grid world's own, or FrozenLake-style through the wrapper."""
    if wrapped:
        return [lambda: ExploringStarts(gym.make("GridWorld4x3-v0")) for _ in range(n)]
    return [lambda: gym.make("GridWorld4x3-v0", exploring_starts=True) for _ in range(n)]


def test_sb3_vec_envs_of_wrapped_envs_and_of_grid_worlds_are_placed_copy_by_copy():
    lakes = [lambda: ExploringStarts(gym.make("FrozenLake-v1")) for _ in range(3)]
    for env in (DummyVecEnv(lakes), SubprocVecEnv(lakes, start_method="fork"), VecMonitor(DummyVecEnv(lakes))):
        placer = start_placer(env)
        assert type(placer).__name__ == "_WrapperPlacer"
        np.testing.assert_array_equal(placer.placeable_starts(), [0, 1, 2, 3, 4, 6, 8, 9, 10, 13, 14])  # no hole
        observations = env.reset()
        placed = placer.place(np.array([0, 2]), np.array([14, 13]), observations)
        assert placed.tolist() == [14, observations[1], 13] and env.get_attr("s") == [14, observations[1], 13]
        env.close()
    worlds = DummyVecEnv(grid_worlds(2, wrapped=False))  # a grid world's own exploring starts
    np.testing.assert_array_equal(start_placer(worlds).placeable_starts(), FREE_4X3)
    assert start_placer(VecCheckNan(worlds)) is None  # a VecEnvWrapper that might change observations


def test_racing_on_an_sb3_vec_env_gives_the_close_races_more_episodes():
    # 100,000 steps of 4 copies are about 3,000 episodes past the warm-up; they give the two close races (UP against
    # LEFT in cell 6, LEFT against DOWN in cell 11) about 4 times the episodes that uniform starts give them
    counts = {}
    for rule in ("uniform", "racing"):
        env = VecMonitor(DummyVecEnv(grid_worlds(4, wrapped=False)))
        env.seed(0)
        m = MonteCarloControl("TabularPolicy", env, gamma=GAMMA, seed=0, start_rule=rule)
        m.learn(100_000)
        counts[rule] = m.visit_counts[6, LEFT] + m.visit_counts[11, DOWN]
        assert (type(m._placer).__name__ == "_WrapperPlacer") == (rule == "racing")
    assert counts["racing"] > 3 * counts["uniform"]


def test_place_start_puts_a_just_reset_env_in_a_start_and_refuses_any_other():
    for env in (ExploringStarts(gym.make("FrozenLake-v1")), gym.make("GridWorld4x3-v0").unwrapped):
        env.reset(seed=0)
        starts = env.placeable_starts()
        assert env.place_start(int(starts[-1])) == starts[-1] and env.unwrapped.s == starts[-1]
    lake = ExploringStarts(gym.make("FrozenLake-v1"))
    lake.reset(seed=0)
    with pytest.raises(ValueError, match=r"start state 5 is not one of this wrapper's start states; allowed: \[0, 1"):
        lake.place_start(5)  # a hole
    world = gym.make("GridWorld4x3-v0").unwrapped
    world.reset(seed=0)
    with pytest.raises(ValueError, match=r"start state 3 is not a free, non-terminal cell index; allowed: \[0, 1"):
        world.place_start(3)
    assert world.s == 8  # where it was reset: the bottom-left cell


def test_an_env_that_cannot_place_its_copies_warns_once_and_keeps_uniform_starts():
    def unknown_wrapper() -> VecCheckNan:  # a VecEnvWrapper sb3-mc does not know: it might change observations
        return VecCheckNan(DummyVecEnv(grid_worlds(1, wrapped=False)))

    racing = MonteCarloControl("TabularPolicy", unknown_wrapper(), gamma=GAMMA, seed=0, start_rule="racing")
    uniform = MonteCarloControl("TabularPolicy", unknown_wrapper(), gamma=GAMMA, seed=0)
    for m in (racing, uniform):
        m.env.seed(0)
    with pytest.warns(UserWarning, match="start_rule='racing' needs a VecEnv that can put its copies in chosen"):
        racing.learn(2_000)
    uniform.learn(2_000)
    racing.learn(2_000, reset_num_timesteps=False)  # no second warning (pytest's filter would raise it: see pyproject)
    uniform.learn(2_000, reset_num_timesteps=False)
    np.testing.assert_array_equal(racing.q_table, uniform.q_table)


def test_the_racing_statistics_are_saved_and_loaded(tmp_path):
    m = model("racing", n_envs=16)
    m.learn(60_000)
    m.save(tmp_path / "racing")
    loaded = MonteCarloControl.load(tmp_path / "racing", env=GridWorldVecEnv(16, seed=0, exploring_starts=True))
    assert loaded.start_rule == "racing"
    for name in ("counts", "weights", "squared_weights", "weighted_sums", "weighted_squares"):
        np.testing.assert_array_equal(getattr(loaded._racing, name), getattr(m._racing, name))
    loaded.learn(5_000, reset_num_timesteps=False)
    assert loaded._racing.counts.sum() > m._racing.counts.sum()
