"""One (algorithm, seed) run of a comparison: the defaults, the training envs, the checkpoints and their metrics.

Every run trains one SB3 model and records a row at every checkpoint (every `eval_every` env steps and at the
end of training):

- ``algo, seed, timesteps``: which run, and the model's ``num_timesteps`` at the checkpoint;
- ``wall_time_s``: seconds spent in ``learn`` up to the checkpoint, *excluding* the time spent evaluating
  checkpoints (so adding checkpoints does not make an algorithm look slower);
- ``policy_value``: the exact value (dynamic programming, :func:`sb3_mc.dp.policy_evaluation`) of the model's
  deterministic greedy policy, averaged over the env's start distribution (``unwrapped.initial_state_distrib``
  for the toy-text envs, the layout's ``start_state`` for the grid worlds);
- ``optimal_value``: the same for the dynamic-programming optimum;
- ``optimal_action_fraction``: the share of the reachable non-terminal states (the grid world's free cells;
  for toy-text envs the states reachable from the start without the episode ending) whose greedy action is
  optimal, ties within 1e-9 of ``max_a Q*`` counting as optimal (at gamma = 1 an action that loops at no cost,
  such as FrozenLake's walking into a wall, ties with the best one without being optimal if taken forever: the
  value gap is the stricter measure there);
- ``eval_return_mean, eval_return_std``: SB3's ``evaluate_policy`` of the deterministic greedy policy on a
  separate, plain env (``eval_episodes`` episodes, seeded with ``seed + EVAL_SEED_OFFSET`` at every checkpoint,
  so every checkpoint sees the same env randomness).

The three model-based columns are empty (NaN) for envs without a model. Blackjack-v1 has none of its own, but
its exact model is `sb3_mc.blackjack_model` (values from Gymnasium's deal under the env's `sab` / `natural` rules,
the share over the 280 hands a player can hold).

The greedy policy is a table: for MonteCarloControl its ``greedy_policy``; for PPO and DQN the deterministic
``predict`` of the one-hot observation of every state. The returns are measured by ``evaluate_policy`` with a
small predictor that looks actions up in that table, which is exactly what the model's deterministic
``predict`` would answer (its action depends on the observation only) but costs no network call per step.
"""

from __future__ import annotations

import copy
import re
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

__all__ = [
    "ALGOS",
    "COLUMNS",
    "DEFAULT_CONFIG",
    "EVAL_SEED_OFFSET",
    "CheckpointRecorder",
    "Evaluator",
    "RunResult",
    "RunSpec",
    "linear_schedule",
    "run_one",
]

ALGOS = ("mc", "mc-off-policy", "ppo", "dqn")
DEFAULT_ALGOS = ("mc", "ppo", "dqn")  # what --algos runs unless told
TABULAR_ALGOS = ("mc", "mc-off-policy")  # the Monte Carlo algorithms: tabular observations, true returns

COLUMNS = (
    "algo",
    "seed",
    "timesteps",
    "wall_time_s",
    "policy_value",
    "optimal_value",
    "optimal_action_fraction",
    "eval_return_mean",
    "eval_return_std",
)

EVAL_SEED_OFFSET = 1000  # the eval env of seed s is seeded with s + 1000: never the training env's stream

# Keys of an algorithm's section that are not constructor arguments.
RUN_KEYS = ("n_envs", "reward_scale")

# The defaults of `sb3-mc compare`, updated key by key by a --config YAML file of the same shape. Per algorithm:
# `n_envs` (envs per run), `reward_scale` (ppo / dqn: training rewards times this; evaluation is unscaled) and
# the constructor arguments of MonteCarloControl / PPO / DQN ("lin_<x>" strings are linear schedules).
# `gamma` is shared by all algorithms and by the dynamic-programming optimum.
DEFAULT_CONFIG: dict[str, Any] = {
    # One discount for every algorithm and for the dynamic-programming optimum. 0.999 as in the repo's
    # benches: at gamma = 0.99 the optimal policy of the 4x3 world changes at (2, 2).
    "gamma": 0.999,
    # MonteCarloControl with its own defaults (exploring starts, first visit, recency-weighted averages);
    # 16 copies of the native GridWorldVecEnv for the grid worlds, a DummyVecEnv of 16 otherwise.
    "mc": {"n_envs": 16},
    # OffPolicyMonteCarloControl with its own defaults (epsilon-greedy behaviour, weighted importance sampling),
    # on the same envs as mc.
    "mc-off-policy": {"n_envs": 16},
    # PPO: SB3's defaults except a shorter rollout (4 envs x 256 steps = 1024 steps per update, about 150
    # episodes of the 4x3 world) and a small entropy bonus.
    "ppo": {
        "n_envs": 4,
        "learning_rate": 3e-4,
        "n_steps": 256,
        "batch_size": 64,
        "n_epochs": 10,
        "gae_lambda": 0.95,
        "clip_range": 0.2,
        "ent_coef": 0.01,
    },
    # DQN: a linearly decaying learning rate (the Q gaps that decide the optimal policy are about 0.02, smaller
    # than the noise of a constant step); the rewards halved in training (reward_scale) so that TD errors stay
    # below 1, where SB3's Huber loss is a squared loss: with errors beyond 1 (the -1 of the stairs) the clipped
    # gradient biases Q towards the median outcome, which overrates (1, 2) UP by about 0.09 and turns (2, 2) UP
    # instead of LEFT; and no hidden layers (net_arch []): a linear Q on one-hot inputs is a table of Q(s, a)
    # trained by Adam. With SB3's [64, 64] the updates of the often visited cells drag the Q values of the
    # rarely visited ones and the greedy action of the off-path cells keeps flipping.
    "dqn": {
        "n_envs": 1,
        "reward_scale": 0.5,
        "learning_rate": "lin_1e-3",
        "buffer_size": 50_000,
        "learning_starts": 1000,
        "batch_size": 128,
        "train_freq": 4,
        "gradient_steps": 1,
        "target_update_interval": 500,
        "exploration_fraction": 0.3,
        "exploration_initial_eps": 1.0,
        "exploration_final_eps": 0.05,
        "policy_kwargs": {"net_arch": []},
    },
}

_LINEAR = re.compile(r"^lin_([-+0-9.eE]+)$")
_ACTIVATIONS = {"tanh": "Tanh", "relu": "ReLU", "elu": "ELU", "leaky_relu": "LeakyReLU", "gelu": "GELU"}


def linear_schedule(initial: float) -> Callable[[float], float]:
    """An SB3 schedule falling linearly from `initial` (start of training) to 0 (end); "lin_<x>" in a config."""

    def schedule(progress_remaining: float) -> float:
        return progress_remaining * initial

    return schedule


def _resolve(value: Any) -> Any:
    """Config values to constructor values: "lin_<x>" strings become linear schedules."""
    if isinstance(value, str):
        match = _LINEAR.match(value)
        if match:
            return linear_schedule(float(match.group(1)))
    return value


def _policy_kwargs(kwargs: Any) -> Any:
    """`activation_fn` may be given by name ("tanh", "relu", ...) in a config."""
    if not isinstance(kwargs, dict) or not isinstance(kwargs.get("activation_fn"), str):
        return kwargs
    import torch.nn as nn

    name = kwargs["activation_fn"]
    cls_name = _ACTIVATIONS.get(name.lower(), name)
    if not hasattr(nn, cls_name):
        choices = ", ".join(_ACTIVATIONS)
        raise ValueError(f"policy_kwargs.activation_fn {name!r} is not a torch.nn activation; use one of {choices}")
    return {**kwargs, "activation_fn": getattr(nn, cls_name)}


# ------------------------------------------------------------------------------------------- specs
@dataclass(frozen=True)
class RunSpec:
    """Everything one run needs (picklable, so that it travels to worker processes and Ray tasks)."""

    algo: str
    seed: int
    env_id: str
    env_kwargs: dict[str, Any]
    timesteps: int
    eval_every: int
    eval_episodes: int
    gamma: float
    settings: dict[str, Any]  # the algorithm's config section: n_envs, reward_scale and constructor arguments
    gym_packages: tuple[str, ...] = ()  # imported by run_one first: workers are fresh processes

    @property
    def n_envs(self) -> int:
        return int(self.settings.get("n_envs", 1))

    @property
    def hyperparams(self) -> dict[str, Any]:
        return {k: v for k, v in self.settings.items() if k not in RUN_KEYS}


@dataclass
class RunResult:
    """The rows of a run, or the error that stopped it (then `rows` is empty)."""

    algo: str
    seed: int
    rows: list[dict[str, Any]] = field(default_factory=list)
    error: str | None = None
    traceback: str | None = None
    seconds: float = 0.0


# ------------------------------------------------------------------------------------------- envs
def make_training_env(spec: RunSpec):
    """The VecEnv a run trains on.

    mc: GridWorldVecEnv with exploring starts for the grid worlds, else a DummyVecEnv of
    `make_with_exploring_starts` envs (exploring starts off if the mc section sets `exploring_starts: false`).
    ppo / dqn: a DummyVecEnv of the plain env with one-hot observations (and rewards times `reward_scale`).
    """
    from stable_baselines3.common.env_util import make_vec_env

    import envs  # noqa: F401  (registers the grid worlds)
    from sb3_mc.common.exploring_starts import is_grid_world_id, make_env
    from sb3_mc.compare.one_hot import OneHotObservation

    env_id, env_kwargs = spec.env_id, dict(spec.env_kwargs)
    if spec.algo in TABULAR_ALGOS:
        exploring = bool(spec.settings.get("exploring_starts", True))
        if is_grid_world_id(env_id):
            from envs import GridWorldVecEnv

            kwargs = {"exploring_starts": True, **env_kwargs} if exploring else env_kwargs
            return GridWorldVecEnv(spec.n_envs, seed=spec.seed, **kwargs)

        def make_mc() -> gym.Env:
            return make_env(env_id, exploring_starts=exploring, **env_kwargs)

        return make_vec_env(make_mc, n_envs=spec.n_envs, seed=spec.seed)

    scale = float(spec.settings.get("reward_scale", 1.0))

    def make_deep() -> gym.Env:
        env: gym.Env = OneHotObservation(gym.make(env_id, **env_kwargs))
        if scale != 1.0:
            env = gym.wrappers.TransformReward(env, lambda r: scale * r)
        return env

    return make_vec_env(make_deep, n_envs=spec.n_envs, seed=spec.seed)


def make_model(spec: RunSpec, env):
    """The SB3 model of a run: MonteCarloControl, or PPO / DQN with MlpPolicy, seeded with the run's seed."""
    kwargs = {key: _resolve(value) for key, value in spec.hyperparams.items()}
    if "policy_kwargs" in kwargs:
        kwargs["policy_kwargs"] = _policy_kwargs(kwargs["policy_kwargs"])
    common = {"gamma": spec.gamma, "seed": spec.seed, "verbose": 0, "device": "cpu"}
    if spec.algo == "mc":
        from sb3_mc import MonteCarloControl

        return MonteCarloControl("TabularPolicy", env, **common, **kwargs)
    if spec.algo == "mc-off-policy":
        from sb3_mc import OffPolicyMonteCarloControl

        return OffPolicyMonteCarloControl("TabularPolicy", env, **common, **kwargs)
    if spec.algo == "ppo":
        from stable_baselines3 import PPO

        return PPO("MlpPolicy", env, **common, **kwargs)
    if spec.algo == "dqn":
        from stable_baselines3 import DQN

        return DQN("MlpPolicy", env, **common, **kwargs)
    raise ValueError(f"unknown algorithm {spec.algo!r}; choose from {', '.join(ALGOS)}")


# -------------------------------------------------------------------------------------- evaluation
def start_distribution(env: gym.Env, n_states: int) -> np.ndarray:
    """The env's start distribution over state indices, without exploring starts.

    Toy-text envs: `unwrapped.initial_state_distrib`; grid worlds: the layout's `start_state`; other envs with
    a model: the empirical distribution of 100 seeded resets.
    """
    base = env.unwrapped
    layout = getattr(base, "layout", None)
    if layout is not None and hasattr(layout, "start_state"):
        dist = np.zeros(n_states)
        dist[int(layout.start_state)] = 1.0
        return dist
    initial = getattr(base, "initial_state_distrib", None)
    if initial is not None:
        dist = np.asarray(initial, dtype=np.float64).reshape(-1)
        return dist / dist.sum()
    dist = np.zeros(n_states)
    first = int(getattr(env.observation_space, "start", 0))  # Discrete(n, start=k): state index = observation - k
    for seed in range(100):
        obs, _ = env.reset(seed=seed)
        dist[int(obs) - first] += 1.0
    return dist / dist.sum()


def evaluated_states(env: gym.Env, start: np.ndarray) -> np.ndarray:
    """The states whose greedy action `optimal_action_fraction` checks (reachable and non-terminal)."""
    base = env.unwrapped
    layout = getattr(base, "layout", None)
    if layout is not None and hasattr(layout, "start_states"):
        return np.asarray(layout.start_states, dtype=np.int64)
    from sb3_mc.common.exploring_starts import _reachable_start_states

    return np.asarray(_reachable_start_states(base.P, start), dtype=np.int64)


class TablePredictor:
    """A `predict` that looks the action of each observation up in a table of state -> action (for evaluate_policy)."""

    def __init__(self, indexer: Any, table: np.ndarray, action_start: int = 0) -> None:
        self.indexer = indexer
        self.actions = np.asarray(table, dtype=np.int64) + int(action_start)

    def predict(
        self, observation: Any, state: Any = None, episode_start: Any = None, deterministic: bool = True
    ) -> tuple[np.ndarray, None]:
        return self.actions[self.indexer.index_batch(observation)], None


def _blackjack_rules(env: gym.Env):
    """Blackjack-v1's rules when `env` plays Blackjack (its exact model is `sb3_mc.blackjack_model`), else None."""
    from gymnasium.envs.toy_text.blackjack import BlackjackEnv

    if not isinstance(env.unwrapped, BlackjackEnv):
        return None
    from sb3_mc import blackjack_model as bm

    return bm.rules_of(env)


# Above this many states policy iteration needs many sparse solves (27 s at 300x300); value iteration is faster.
PI_MAX_STATES = 20_000


class Evaluator:
    """The checkpoint metrics of one env: the DP optimum (if the env has a model) and the seeded eval env.

    :param env_id: the env id
    :param env_kwargs: its kwargs (the eval env is `gym.make(env_id, **env_kwargs)`, no exploring starts)
    :param gamma: the discount of the values
    :param eval_episodes: episodes per `evaluate_policy`
    :param eval_seed: seed of the eval env at every checkpoint
    """

    def __init__(self, env_id: str, env_kwargs: dict[str, Any], gamma: float, eval_episodes: int, eval_seed: int):
        import envs  # noqa: F401
        from sb3_mc.common.tabular_spaces import StateIndexer, check_tabular_spaces
        from sb3_mc.compare.one_hot import OneHotEncoder

        self.env_id, self.env_kwargs, self.gamma = env_id, dict(env_kwargs), float(gamma)
        self.eval_episodes, self.eval_seed = int(eval_episodes), int(eval_seed)
        probe = gym.make(env_id, **self.env_kwargs)
        check_tabular_spaces(probe.observation_space, probe.action_space)
        self.indexer = StateIndexer(probe.observation_space)
        self.n_states = self.indexer.n_states
        self.action_start = int(probe.action_space.start)
        self.encoder = OneHotEncoder(probe.observation_space)
        self._one_hot_states: np.ndarray | None = None
        self.blackjack_rules = _blackjack_rules(probe)
        self.model = self._tabular_model(probe)
        if self.model is not None:
            if self.blackjack_rules is None:
                self.start = start_distribution(probe, self.n_states)
                self.states = evaluated_states(probe, self.start)
            else:
                from sb3_mc import blackjack_model as bm

                self.start = bm.initial_distribution()
                self.states = np.array([bm.state_index(*hand) for hand in bm.reachable_states()])
            solution = self._solve()
            self.q_star = solution.Q
            self.optimal_policy = solution.policy  # not argmax Q*: at gamma = 1 a zero-cost loop can tie with it
            self.optimal_value = self.policy_value(self.optimal_policy)
        probe.close()
        self._eval_env = None

    def _tabular_model(self, env: gym.Env):
        from sb3_mc.dp import tabular_model

        if self.blackjack_rules is not None:
            from sb3_mc import blackjack_model as bm

            return bm.blackjack_tabular_model()
        try:
            return tabular_model(env)
        except ValueError:
            return None

    def policy_value(self, table: np.ndarray) -> float:
        """The exact value of a deterministic policy from the env's own start distribution."""
        from sb3_mc.dp import policy_evaluation

        if self.blackjack_rules is not None:
            from sb3_mc import blackjack_model as bm

            return bm.policy_start_value(table, self.blackjack_rules, self.gamma)
        return self._start_value(policy_evaluation(self.model, table, self.gamma))

    def _solve(self):
        from sb3_mc.dp import policy_iteration, value_iteration

        if self.model.n_states <= PI_MAX_STATES:
            try:  # exact evaluation inside: Q* to machine precision, so the 1e-9 tie tolerance means what it says
                return policy_iteration(self.model, gamma=self.gamma)
            except RuntimeError:
                pass
        return value_iteration(self.model, gamma=self.gamma, tol=1e-12)  # ends on the exact optimum too

    def _start_value(self, values: np.ndarray) -> float:
        support = self.start > 0
        return float(np.dot(self.start[support], values[support]))

    @property
    def has_model(self) -> bool:
        return self.model is not None

    # ------------------------------------------------------------------------------- greedy policy
    def one_hot_states(self) -> np.ndarray:
        """The one-hot observation of every state, (n_states, size) float32 (what PPO and DQN see)."""
        if self._one_hot_states is None:
            self._one_hot_states = self.encoder.encode_batch(
                [self.indexer.observation(s) for s in range(self.n_states)]
            )
        return self._one_hot_states

    def greedy_table(self, model: Any) -> np.ndarray:
        """The model's deterministic action (0-based) in every state."""
        if hasattr(model, "greedy_policy"):
            return np.asarray(model.greedy_policy, dtype=np.int64).copy()
        actions, _ = model.predict(self.one_hot_states(), deterministic=True)
        return np.asarray(actions, dtype=np.int64).reshape(self.n_states) - self.action_start

    # ------------------------------------------------------------------------------------- metrics
    def model_metrics(self, table: np.ndarray) -> tuple[float, float, float]:
        """(policy_value, optimal_value, optimal_action_fraction); NaNs without a model."""
        from sb3_mc.dp import optimal_actions

        if self.model is None:
            return float("nan"), float("nan"), float("nan")

        value = self.policy_value(table)
        optimal = optimal_actions(self.q_star[self.states])[np.arange(self.states.size), table[self.states]]
        fraction = float(optimal.mean()) if self.states.size else float("nan")
        return value, float(self.optimal_value), fraction

    def _make_eval_env(self):
        from stable_baselines3.common.monitor import Monitor
        from stable_baselines3.common.vec_env import DummyVecEnv

        from sb3_mc.common.time_limits import with_time_limit

        env_id = self.env_id
        # evaluated from the env's own start, as `policy_value` is: a grid world's random starts are for training
        kwargs = {key: value for key, value in self.env_kwargs.items() if key != "exploring_starts"}
        n = min(self.eval_episodes, 8)
        return DummyVecEnv([lambda: Monitor(with_time_limit(gym.make(env_id, **kwargs))) for _ in range(n)])

    def eval_returns(self, table: np.ndarray) -> tuple[float, float]:
        """Mean and std of the return of the greedy table, by `evaluate_policy` on the seeded eval env."""
        from stable_baselines3.common.evaluation import evaluate_policy

        if self._eval_env is None:
            self._eval_env = self._make_eval_env()
        self._eval_env.seed(self.eval_seed)
        predictor = TablePredictor(self.indexer, table, self.action_start)
        mean, std = evaluate_policy(
            predictor, self._eval_env, n_eval_episodes=self.eval_episodes, deterministic=True, warn=False
        )
        return float(mean), float(std)

    def close(self) -> None:
        if self._eval_env is not None:
            self._eval_env.close()
            self._eval_env = None


class CheckpointRecorder(BaseCallback):
    """Records a row at the first step at or past every multiple of `every` below `total`, and at the end.

    A run of `total` steps therefore has ceil(total / every) rows, whatever the algorithm's number of envs
    or rollout length (on-policy algorithms may overshoot `total` to finish a rollout; the last row is taken
    when `learn` ends, at the final `num_timesteps`).
    """

    def __init__(self, evaluator: Evaluator, algo: str, seed: int, every: int, total: int) -> None:
        super().__init__()
        self.evaluator, self.algo, self.seed = evaluator, algo, int(seed)
        self.every, self.total = int(every), int(total)
        self.next_checkpoint = self.every
        self.rows: list[dict[str, Any]] = []
        self._start = 0.0
        self._eval_seconds = 0.0

    def _on_training_start(self) -> None:
        self._start = time.perf_counter()
        self._eval_seconds = 0.0

    def _on_step(self) -> bool:
        if self.num_timesteps >= self.next_checkpoint and self.next_checkpoint < self.total:
            self.record()
            while self.next_checkpoint <= self.num_timesteps:
                self.next_checkpoint += self.every
        return True

    def _on_training_end(self) -> None:
        self.record()

    def record(self) -> None:
        wall = time.perf_counter() - self._start - self._eval_seconds
        began = time.perf_counter()
        table = self.evaluator.greedy_table(self.model)
        policy_value, optimal_value, fraction = self.evaluator.model_metrics(table)
        mean, std = self.evaluator.eval_returns(table)
        self._eval_seconds += time.perf_counter() - began
        self.rows.append(
            {
                "algo": self.algo,
                "seed": self.seed,
                "timesteps": int(self.model.num_timesteps),
                "wall_time_s": round(wall, 4),
                "policy_value": policy_value,
                "optimal_value": optimal_value,
                "optimal_action_fraction": fraction,
                "eval_return_mean": mean,
                "eval_return_std": std,
            }
        )


def configure_worker() -> None:
    """One torch thread per run (runs are parallel processes; it also makes CPU results reproducible)."""
    import torch

    torch.set_num_threads(1)
    try:
        torch.set_num_interop_threads(1)
    except RuntimeError:  # already set, or parallel work has started in this process
        pass


def run_one(spec: RunSpec) -> RunResult:
    """Train one (algorithm, seed) run and return its checkpoint rows, or the error that stopped it.

    Its gym packages are imported first, so that a bare env id of theirs is known in a fresh worker process.
    It never raises for a failing run: the error string and traceback are in the result, and its rows are
    dropped (a comparison keeps only the runs that finished).
    """
    import warnings

    from sb3_mc.common.env_ids import import_gym_packages

    configure_worker()
    began = time.perf_counter()
    evaluator = None
    try:
        import_gym_packages(spec.gym_packages)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            evaluator = Evaluator(
                spec.env_id, spec.env_kwargs, spec.gamma, spec.eval_episodes, spec.seed + EVAL_SEED_OFFSET
            )
            env = make_training_env(spec)
            model = make_model(spec, env)
            recorder = CheckpointRecorder(evaluator, spec.algo, spec.seed, spec.eval_every, spec.timesteps)
            model.learn(spec.timesteps, callback=recorder)
            env.close()
        return RunResult(spec.algo, spec.seed, rows=recorder.rows, seconds=time.perf_counter() - began)
    except Exception as error:  # a failing run is a result, not a crash of the comparison
        message = f"{type(error).__name__}: {error}".strip().splitlines()[0] if str(error) else type(error).__name__
        return RunResult(
            spec.algo,
            spec.seed,
            error=message,
            traceback=traceback.format_exc(),
            seconds=time.perf_counter() - began,
        )
    finally:
        if evaluator is not None:
            evaluator.close()


def merge_config(user: dict[str, Any] | None) -> dict[str, Any]:
    """The defaults updated with a user config: `gamma` replaced, each algorithm's section merged key by key.

    A key set to None (YAML `null`) in an algorithm's section removes it, so the SB3 default applies.
    """
    config = copy.deepcopy(DEFAULT_CONFIG)
    for key, value in (user or {}).items():
        if key in ALGOS:
            section = config.setdefault(key, {})
            for name, setting in (value or {}).items():
                if setting is None:
                    section.pop(name, None)
                else:
                    section[name] = setting
        else:
            config[key] = value
    return config
