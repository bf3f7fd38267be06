"""A test-only `BaseAlgorithm` for `sb3-mc compare --algos custom_algorithm:FixedActionAlgorithm`.

It always takes the same action (`action`, a constructor argument), so the exact value of its greedy policy is
known without training; the tests folder on PYTHONPATH makes this module importable in compare's workers.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.policies import BasePolicy


class FixedActionPolicy(BasePolicy):
    """Answers `action` to every observation.

    :param observation_space: the env's observation space
    :param action_space: the env's (Discrete) action space
    :param action: the action it takes, 0-based
    """

    def __init__(self, observation_space: spaces.Space, action_space: spaces.Space, action: int = 0) -> None:
        super().__init__(observation_space, action_space)
        self.action = int(action)

    def _predict(self, observation: Any, deterministic: bool = False) -> th.Tensor:
        return th.full((observation.shape[0],), self.action, dtype=th.long)

    def forward(self, observation: Any, deterministic: bool = False) -> th.Tensor:
        return self._predict(observation, deterministic)


class FixedActionAlgorithm(BaseAlgorithm):
    """Steps its envs with one fixed action and learns nothing.

    :param policy: "MlpPolicy" (the name compare builds deep algorithms with)
    :param env: the training VecEnv
    :param action: the action it always takes
    :param gamma: taken, as SB3's algorithms take it; unused
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MlpPolicy": FixedActionPolicy}

    def __init__(self, policy: Any, env: Any, action: int = 0, gamma: float = 0.99, **kwargs: Any) -> None:
        super().__init__(
            policy, env, learning_rate=0.0, support_multi_env=True, supported_action_spaces=(spaces.Discrete,), **kwargs
        )
        self.action, self.gamma = int(action), gamma
        self._setup_model()

    def _setup_model(self) -> None:
        self._setup_lr_schedule()
        self.set_random_seed(self.seed)
        self.policy = self.policy_class(self.observation_space, self.action_space, action=self.action)

    def learn(
        self,
        total_timesteps: int,
        callback: Any = None,
        log_interval: int = 100,
        tb_log_name: str = "run",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> FixedActionAlgorithm:
        total_timesteps, callback = self._setup_learn(total_timesteps, callback, reset_num_timesteps, tb_log_name)
        callback.on_training_start(locals(), globals())
        assert self.env is not None
        while self.num_timesteps < total_timesteps:
            actions = np.full(self.env.num_envs, self.action, dtype=np.int64)
            self._last_obs, _, _, _ = self.env.step(actions)
            self.num_timesteps += self.env.num_envs
            callback.update_locals(locals())
            if not callback.on_step():
                break
        callback.on_training_end()
        return self
