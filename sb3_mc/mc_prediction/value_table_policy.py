"""`ValueTablePolicy`: where the state values of Monte Carlo prediction live."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import PyTorchObs

from envs.memory import check_fits
from sb3_mc.common.saved_tables import SavedTableKeys
from sb3_mc.common.tabular_spaces import StateIndexer, check_tabular_spaces


class ValueTablePolicy(SavedTableKeys, BasePolicy):
    """V(s) estimates (n_states, float64), the weight behind each and their visit counts, as torch buffers.

    The buffers `value_tensor`, `weight_tensor` and `count_tensor` are saved under the keys `value_table`,
    `weight_table` and `visit_counts`; `values`, `weights` and `counts` are numpy views of them.

    The weight is the (recency-weighted) number of returns on-policy and for ordinary importance sampling, the
    cumulative importance weight C(s) for weighted importance sampling. It holds values, not a way of acting:
    `MonteCarloPrediction` acts with the policy it evaluates, or off-policy with its behaviour policy.

    :param observation_space: Discrete, MultiDiscrete or Tuple of Discrete
    :param action_space: Discrete
    """

    SAVED_KEYS = {"value_tensor": "value_table", "weight_tensor": "weight_table", "count_tensor": "visit_counts"}
    value_tensor: th.Tensor  # the buffers registered in __init__
    weight_tensor: th.Tensor
    count_tensor: th.Tensor

    def __init__(self, observation_space: spaces.Space, action_space: spaces.Space, **kwargs: Any) -> None:
        check_tabular_spaces(observation_space, action_space)
        if kwargs:
            raise ValueError(f"ValueTablePolicy takes no policy_kwargs, got {sorted(kwargs)}")
        indexer = StateIndexer(observation_space)
        check_fits(f"a value table of {indexer.n_states:,} states", indexer.n_states * 24, 24, "states")
        super().__init__(observation_space, action_space, normalize_images=False)
        self.indexer = indexer
        self.n_states = self.indexer.n_states
        self.register_buffer("value_tensor", th.zeros(self.n_states, dtype=th.float64))
        self.register_buffer("weight_tensor", th.zeros(self.n_states, dtype=th.float64))
        self.register_buffer("count_tensor", th.zeros(self.n_states, dtype=th.int64))

    @property
    def values(self) -> np.ndarray:
        return self.value_tensor.numpy()

    @property
    def weights(self) -> np.ndarray:
        return self.weight_tensor.numpy()

    @property
    def counts(self) -> np.ndarray:
        return self.count_tensor.numpy()

    def _predict(self, observation: PyTorchObs, deterministic: bool = False) -> th.Tensor:
        raise NotImplementedError("a ValueTablePolicy does not act: use MonteCarloPrediction.predict")

    def forward(self, obs: th.Tensor) -> th.Tensor:
        """V of a tensor of state indices."""
        return self.value_tensor[obs.to(th.int64).reshape(-1)]

    def _get_constructor_parameters(self) -> dict[str, Any]:
        return {"observation_space": self.observation_space, "action_space": self.action_space}
