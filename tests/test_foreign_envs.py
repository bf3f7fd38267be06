"""MonteCarloControl on envs nobody here wrote: gym-classics2's grid worlds and walks (PyPI, GPL-3.0).

They are used as a user would: registered by the package's own `register()`, made with `gym.make`, randomised
through `ExploringStarts(set_state=...)` (the package has no `P` and no `s`, its state is `unwrapped.state`,
its observations are ids from `state2id`), and judged by exact dynamic programming on the model the package
exposes (`unwrapped.model(state, action)`). What the package itself does differently from Gymnasium's toy-text
envs, and left as it is here:

- importing it registers nothing: `gym_classics2.register()` must be called (once: a second call warns);
- no env has a time limit, so a greedy policy that loops never ends its episode (sb3-mc's "auto" cut handles it);
- the observation space includes the terminal (goal) states, and in the plain grid worlds (the L-maze) the
  model lets a robot walk out of a goal with reward 0; episodes never start there, so only `start_states` must
  leave them out;
- `19Walk-v0` and `5Walk-v0` have no `render_modes` metadata (Gymnasium warns when SB3 asks for rgb_array);
- seeding works: `reset(seed=...)` seeds the env's generator and runs are reproducible (checked below).
"""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.env_util import make_vec_env

from sb3_mc import ExploringStarts, MonteCarloControl, dp

gym_classics2 = pytest.importorskip(
    "gym_classics2", reason="gym-classics2 is a test dependency (pip install -e .[dev])"
)
if "19Walk-v0" not in gym.registry:
    gym_classics2.register()

pytestmark = pytest.mark.filterwarnings("ignore:.*render_mode.*:UserWarning")


def toy_text_model(env: gym.Env) -> dict:
    """The package's `model(state, action)` as Gymnasium's `P[s][a] = [(prob, next, reward, terminated)]`."""
    base = env.unwrapped
    model = {}
    for s in base.states():
        model[s] = {}
        for a in base.actions():
            nexts, rewards, dones, probs = base.model(s, a)
            model[s][a] = [
                (float(p), int(n), float(r), bool(d)) for n, r, d, p in zip(nexts, rewards, dones, probs, strict=True)
            ]
    return model


def non_terminal_ids(env: gym.Env) -> list[int]:
    base = env.unwrapped
    goals = set(getattr(base, "goal_states", ()))
    return [s for s in base.states() if base.id2state(s) not in goals]


def put_in_state(env: gym.Env, observation: int) -> None:
    base = env.unwrapped
    base.state = base.id2state(int(observation))


def randomised(env: gym.Env) -> ExploringStarts:
    return ExploringStarts(env, set_state=put_in_state, start_states=non_terminal_ids(env))


def share_optimal(env_id: str, model: MonteCarloControl, gamma: float) -> float:
    """Share of the non-terminal states whose greedy action is optimal (Q* ties within 1e-9 count)."""
    env = gym.make(env_id)
    q_star = dp.policy_iteration(toy_text_model(env), gamma=gamma).Q
    states = np.array(non_terminal_ids(env))
    chosen = q_star[states, model.greedy_policy[states]]
    return float(np.mean(chosen >= q_star[states].max(axis=1) - 1e-9))


@pytest.mark.parametrize(
    "env_id, gamma, steps",
    [
        ("ClassicGridworld-v1", 1.0, 150_000),  # Russell & Norvig's 4x3 world, as the package writes it
        ("19Walk-v0", 1.0, 40_000),  # rewards 0 until an end: -1 left, +1 right (15,000 suffice for seeds 0-7)
        ("LMaze-v0", 0.99, 400_000),  # deterministic maze, +1 at the goal: gamma < 1 makes the shortest way optimal
        ("CliffWalk-v1", 1.0, 150_000),  # -1 a step, -100 and back to the start for the cliff, no time limit
    ],
)
def test_exploring_starts_through_a_state_setter_reach_the_optimal_policy(env_id, gamma, steps):
    # Budgets, measured on seeds 0-3: 100,000 steps reach the optimum of the 4x3 world and of the cliff (50,000 not
    # always), 200,000 that of the L-maze on three seeds of four; 19Walk's 15,000 on seeds 0-7.
    env = make_vec_env(env_id, n_envs=8, seed=0, wrapper_class=randomised)
    model = MonteCarloControl("TabularPolicy", env, gamma=gamma, seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # the "auto" cut of looping episodes says so once
        model.learn(steps)
    assert share_optimal(env_id, model, gamma) == 1.0
    assert model.visited[non_terminal_ids(gym.make(env_id))].all()


def test_epsilon_soft_control_on_a_walk_with_rewards_only_at_the_ends():
    # No exploring starts: epsilon-soft behaviour from the package's own start (the middle of the walk). Every
    # state the policy reaches learns to walk right; the far left, which an epsilon-soft walker that goes right
    # hardly ever sees again, may keep an early estimate (so the share is checked on the states from the start).
    env = make_vec_env("19Walk-v0", n_envs=8, seed=0)
    model = MonteCarloControl("TabularPolicy", env, exploring_starts=False, epsilon=0.1, seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        model.learn(200_000)
    model_p = toy_text_model(gym.make("19Walk-v0"))
    start = 9
    assert dp.policy_evaluation(model_p, model.greedy_policy, gamma=1.0)[start] == pytest.approx(1.0)  # the optimum
    np.testing.assert_array_equal(model.greedy_policy[start:], 1)  # RIGHT from the start to the end
    assert model._episode_num > 10_000  # the episodes end: no looping policy is left to the cut


def test_an_env_that_cannot_be_randomised_is_reported_once_when_its_starts_are_seen():
    # The id cannot be given random starts here, but an env's own reset might randomise them: nothing is said at
    # construction, and learning (which sees where episodes start) says it once.
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)
        model = MonteCarloControl("TabularPolicy", "19Walk-v0", seed=0)  # exploring_starts=True by default
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        model.learn(20_000)
        model.learn(20_000)
    messages = [str(w.message) for w in record if "exploring_starts=True" in str(w.message)]
    assert len(messages) == 1 and "the same state" in messages[0] and "set_state" in messages[0]


def test_fixed_starts_are_noticed_in_play():
    # A VecEnv of the plain env says nothing about its starts: the first 100 episodes are watched (5,000 steps hold
    # 150 to 290 episodes of these first policies, so the watch is over within the first learn).
    env = make_vec_env("ClassicGridworld-v1", n_envs=4, seed=0)
    model = MonteCarloControl("TabularPolicy", env, seed=0)
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        model.learn(5_000)
        model.learn(5_000)
    messages = [str(w.message) for w in record if "exploring_starts=True" in str(w.message)]
    assert len(messages) == 1
    assert "the same state" in messages[0] and "set_state" in messages[0] and "epsilon" in messages[0]
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        wrapped = MonteCarloControl(
            "TabularPolicy", make_vec_env("ClassicGridworld-v1", 4, 0, wrapper_class=randomised)
        )
        wrapped.learn(5_000)
    assert not [w for w in record if "exploring_starts=True" in str(w.message)]


def test_runs_are_reproducible():
    def q_table(seed: int) -> np.ndarray:
        env = make_vec_env("ClassicGridworld-v1", n_envs=4, seed=seed, wrapper_class=randomised)
        model = MonteCarloControl("TabularPolicy", env, seed=seed)
        model.learn(2_000)  # 80-90 episodes: the tables of two seeds differ, those of one seed do not
        return model.q_table.copy()

    np.testing.assert_array_equal(q_table(3), q_table(3))
    assert not np.array_equal(q_table(3), q_table(4))
