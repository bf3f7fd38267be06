"""One (algorithm, seed) run of a comparison: its spec, training env and model, and the rows of its checkpoints.

The defaults are in `sb3_mc.cli.compare.config` and the metrics in `sb3_mc.cli.compare.evaluation` (their names are
importable from here too).

Every run trains one SB3 model and records a row at every checkpoint (every `eval_every` env steps and at the
end of training):

- ``algo, seed, timesteps``: which run, and the model's ``num_timesteps`` at the checkpoint;
- ``wall_time_s``: seconds spent in ``learn`` up to the checkpoint, *excluding* the time spent evaluating
  checkpoints (so adding checkpoints does not make an algorithm look slower);
- ``policy_value``: the exact value (dynamic programming, :func:`sb3_mc.dp.policy_evaluation`) of the model's
  deterministic greedy policy, averaged over the env's start distribution
  (:func:`sb3_mc.common.start_states.start_distribution`: ``unwrapped.initial_state_distrib`` for the toy-text
  envs, the layout's ``start_state`` for the grid worlds);
- ``optimal_value``: the same for the dynamic-programming optimum;
- ``optimal_action_fraction``: the share of the states a policy acts in
  (:func:`sb3_mc.common.start_states.agent_states`: the grid world's free cells; for toy-text envs the states
  reachable from the start without the episode ending) whose greedy action is
  optimal, ties within 1e-9 of ``max_a Q*`` counting as optimal (at gamma = 1 an action that loops at no cost,
  such as FrozenLake's walking into a wall, ties with the best one without being optimal if taken forever: the
  value gap is the stricter measure there);
- ``eval_return_mean, eval_return_std``: SB3's ``evaluate_policy`` of the deterministic greedy policy on a
  separate, plain env (``eval_episodes`` episodes, seeded with ``seed + EVAL_SEED_OFFSET`` at every checkpoint,
  so every checkpoint sees the same env randomness).

The three model-based columns are empty (NaN) for envs without a model. Blackjack-v1 has none of its own, but
its exact model is `sb3_mc.blackjack_model` (values from Gymnasium's deal under the env's `sab` / `natural` rules,
the share over the 280 hands a player can hold).

The greedy policy is a table: for MonteCarloControl its ``greedy_policy``; for the deep algorithms (PPO, DQN,
A2C, QR-DQN, ...) the deterministic ``predict`` of the one-hot observation of every state. The returns are
measured by ``evaluate_policy`` with a small predictor that looks actions up in that table, which is exactly what
the model's deterministic ``predict`` would answer (its action depends on the observation only) but costs no
network call per step. RecurrentPPO's action also depends on its LSTM state: its table is what it does from a
fresh state, the memoryless policy it would follow if every step began an episode.
"""

from __future__ import annotations

import copy
import time
import traceback
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import gymnasium as gym

from sb3_mc.cli.compare.algorithms import algorithm, constructor_arguments, load_class
from sb3_mc.cli.compare.config import (
    ALGOS,
    DEFAULT_ALGOS,
    DEFAULT_CONFIG,
    RUN_KEYS,
    TABULAR_ALGOS,
    _policy_kwargs,
    _resolve,
    linear_schedule,
    merge_config,
)
from sb3_mc.cli.compare.evaluation import COLUMNS, CheckpointRecorder, Evaluator, TablePredictor

if TYPE_CHECKING:
    from stable_baselines3.common.base_class import BaseAlgorithm
    from stable_baselines3.common.vec_env import VecEnv

__all__ = [
    "ALGOS",
    "COLUMNS",
    "DEFAULT_ALGOS",
    "DEFAULT_CONFIG",
    "EVAL_SEED_OFFSET",
    "TABULAR_ALGOS",
    "CheckpointRecorder",
    "Evaluator",
    "RunResult",
    "RunSpec",
    "TablePredictor",
    "linear_schedule",
    "make_model",
    "make_training_env",
    "merge_config",
    "run_one",
]

EVAL_SEED_OFFSET = 1000  # the eval env of seed s is seeded with s + 1000: never the training env's stream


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
def make_training_env(spec: RunSpec, option: str | None = None) -> VecEnv:
    """The VecEnv a run trains on.

    The Monte Carlo algorithms (mc, mc-off-policy, a `TabularMonteCarlo` given as module:Class):
    `sb3_mc.cli.env_factory.make_train_env`, the envs of `sb3-mc train` (exploring starts off if the section sets
    `exploring_starts: false`). Every deep algorithm (ppo, dqn, a2c, qrdqn, any other `BaseAlgorithm`): a
    DummyVecEnv of the plain env with one-hot observations (`one_hot.one_hot_env`, rewards times `reward_scale`).
    More Python envs than fit are a CliError naming `option`.
    """
    import envs  # noqa: F401  (registers the grid worlds)
    from sb3_mc.cli.compare.one_hot import one_hot_env
    from sb3_mc.cli.env_factory import make_python_vec_env, make_train_env

    env_id, env_kwargs = spec.env_id, dict(spec.env_kwargs)
    option = option or f"config {spec.algo}.n_envs"
    if algorithm(spec.algo).tabular:
        exploring = bool(spec.settings.get("exploring_starts", True))
        return make_train_env(env_id, env_kwargs, spec.n_envs, spec.seed, exploring, option=option)

    scale = float(spec.settings.get("reward_scale", 1.0))

    def make_deep() -> gym.Env:
        return one_hot_env(gym.make(env_id, **env_kwargs), scale)

    return make_python_vec_env(make_deep, env_id, env_kwargs, spec.n_envs, spec.seed, option)


def make_model(spec: RunSpec, env: VecEnv) -> BaseAlgorithm:
    """The model of a run, seeded with the run's seed: the algorithm's class (`algorithms.load_class`: a known
    name or module:Class, imported here, so in the worker too) with its policy (`TabularPolicy` for the Monte Carlo
    algorithms, `MlpPolicy` for most deep ones) and the section's constructor arguments.

    gamma, seed, verbose and device are passed to every constructor that takes them (ARS has no gamma).
    """
    algo = algorithm(spec.algo)
    cls = load_class(algo)
    # copies: some constructors add to the dicts they are given (QR-DQN puts its optimizer in policy_kwargs), and
    # the section is also the comparison's record of its settings
    kwargs = {key: _resolve(copy.deepcopy(value)) for key, value in spec.hyperparams.items()}
    if "policy_kwargs" in kwargs:
        kwargs["policy_kwargs"] = _policy_kwargs(kwargs["policy_kwargs"])
    common = constructor_arguments(cls, {"gamma": spec.gamma, "seed": spec.seed, "verbose": 0, "device": "cpu"})
    return cls(algo.policy, env, **common, **kwargs)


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
