"""The checkpoint metrics of a comparison: the exact scores of a greedy policy (`sb3_mc.cli.exact`) and its
returns in a seeded eval env, recorded as rows while a model learns."""

from __future__ import annotations

import time
from typing import Any, cast

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import DummyVecEnv

__all__ = ["COLUMNS", "CheckpointRecorder", "Evaluator", "TablePredictor"]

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


class TablePredictor:
    """A `predict` that looks the action of each observation up in a table of state -> action (for evaluate_policy)."""

    def __init__(self, indexer: Any, table: np.ndarray, action_start: int = 0) -> None:
        self.indexer = indexer
        self.actions = np.asarray(table, dtype=np.int64) + int(action_start)

    def predict(
        self, observation: Any, state: Any = None, episode_start: Any = None, deterministic: bool = True
    ) -> tuple[np.ndarray, None]:
        return self.actions[self.indexer.index_batch(observation)], None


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
        from sb3_mc.cli.compare.one_hot import OneHotEncoder
        from sb3_mc.cli.exact import ExactEvaluator
        from sb3_mc.common.tabular_spaces import StateIndexer, check_tabular_spaces

        self.env_id, self.env_kwargs, self.gamma = env_id, dict(env_kwargs), float(gamma)
        self.eval_episodes, self.eval_seed = int(eval_episodes), int(eval_seed)
        probe = gym.make(env_id, **self.env_kwargs)
        action_space = probe.action_space
        check_tabular_spaces(probe.observation_space, action_space)
        assert isinstance(action_space, spaces.Discrete)  # check_tabular_spaces has refused any other
        self.indexer = StateIndexer(probe.observation_space)
        self.n_states = self.indexer.n_states
        self.action_start = int(action_space.start)
        self.encoder = OneHotEncoder(probe.observation_space)
        self._one_hot_states: np.ndarray | None = None
        self.exact = ExactEvaluator(probe, self.gamma)
        self.exact.solution  # noqa: B018  (solved now: an env DP cannot solve is refused before any run starts)
        probe.close()
        self._eval_env: DummyVecEnv | None = None

    @property
    def has_model(self) -> bool:
        return self.exact.has_model

    @property
    def states(self) -> np.ndarray:
        """The states whose greedy action `optimal_action_fraction` checks (where a policy acts)."""
        return self.exact.states

    @property
    def optimal_policy(self) -> np.ndarray:
        return self.exact.optimal_policy

    @property
    def optimal_value(self) -> float:
        return self.exact.optimal_value

    def policy_value(self, table: np.ndarray) -> float:
        """The exact value of a deterministic policy from the env's own start distribution."""
        return self.exact.policy_value(table)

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
        return self.exact.metrics(table)

    def _make_eval_env(self) -> DummyVecEnv:
        from stable_baselines3.common.monitor import Monitor

        from sb3_mc.common.time_limits import with_time_limit

        env_id = self.env_id
        # evaluated from the env's own start, as `policy_value` is: a grid world's random starts are for training
        kwargs = {key: value for key, value in self.env_kwargs.items() if key != "exploring_starts"}
        n = min(self.eval_episodes, 8)
        return EvalVecEnv([lambda: Monitor(with_time_limit(gym.make(env_id, **kwargs))) for _ in range(n)])

    def eval_returns(self, table: np.ndarray) -> tuple[float, float]:
        """Mean and std of the return of the greedy table, by `evaluate_policy` on the seeded eval env."""
        from stable_baselines3.common.evaluation import evaluate_policy

        if self._eval_env is None:
            self._eval_env = self._make_eval_env()
        self._eval_env.seed(self.eval_seed)
        predictor = TablePredictor(self.indexer, table, self.action_start)
        # without return_episode_rewards, evaluate_policy returns two floats (its annotation also allows lists)
        mean, std = cast(
            "tuple[float, float]",
            evaluate_policy(
                predictor, self._eval_env, n_eval_episodes=self.eval_episodes, deterministic=True, warn=False
            ),
        )
        return float(mean), float(std)

    def close(self) -> None:
        if self._eval_env is not None:
            self._eval_env.close()
            self._eval_env = None


class EvalVecEnv(DummyVecEnv):
    """A DummyVecEnv whose `step` hands out its info dicts as they are, not deep copies: `evaluate_policy` only
    reads them, and the copies were a third of an evaluation's time. The envs step as in a DummyVecEnv (the same
    actions, resets and random draws), so the returns are the same."""

    def step_wait(self) -> Any:
        for i, env in enumerate(self.envs):
            obs, reward, terminated, truncated, info = env.step(self.actions[i])
            self.buf_rews[i] = reward
            self.buf_dones[i] = terminated or truncated
            info["TimeLimit.truncated"] = truncated and not terminated
            if self.buf_dones[i]:
                info["terminal_observation"] = obs
                obs, self.reset_infos[i] = env.reset()
            self.buf_infos[i] = info
            self._save_obs(i, obs)
        return self._obs_from_buf(), np.copy(self.buf_rews), np.copy(self.buf_dones), list(self.buf_infos)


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
