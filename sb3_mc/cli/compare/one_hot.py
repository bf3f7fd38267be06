"""`OneHotObservation`: tabular observations as one-hot float vectors, for SB3's `MlpPolicy`.

Every deep algorithm of a comparison (PPO, DQN, A2C, QR-DQN, TRPO, ARS, a module:Class `BaseAlgorithm`) learns
on `one_hot_env`'s env: it needs a `Box` observation to feed a multi-layer perceptron (or ARS's linear policy).
A `Discrete(n)` state index becomes a float32 vector of length n with a single 1; a `Tuple` of `Discrete` spaces
(Blackjack-v1) or a 1-D `MultiDiscrete` becomes the concatenation of one one-hot block per component (length =
the sum of the component sizes, one 1 per block). `start` offsets are honoured: in `Discrete(3, start=-1)` the
observation -1 lights the first position.
"""

from __future__ import annotations

from typing import Any, cast

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from sb3_mc.common.tabular_spaces import StateIndexer

__all__ = ["OneHotEncoder", "OneHotObservation", "one_hot_env", "one_hot_space"]


class OneHotEncoder:
    """The one-hot encoding of one tabular observation space (Discrete, Tuple of Discrete, 1-D MultiDiscrete).

    :param space: the original observation space
    """

    def __init__(self, space: spaces.Space) -> None:
        try:
            indexer = StateIndexer(space)
        except ValueError as error:
            raise ValueError(f"cannot one-hot encode {space}: {error}") from None
        self.kind = indexer.kind
        self.space = space
        self.sizes = indexer.sizes
        self.starts = indexer.starts
        self.offsets = np.concatenate([[0], np.cumsum(self.sizes)[:-1]]).astype(np.int64)
        self.size = int(self.sizes.sum())
        self.observation_space = spaces.Box(low=0.0, high=1.0, shape=(self.size,), dtype=np.float32)

    def _components(self, obs: Any) -> np.ndarray:
        """The observation as a (k,) int array of component values (before removing `start`)."""
        if self.kind == "tuple":
            if len(obs) != len(self.sizes):
                raise ValueError(f"observation {obs!r} does not fit {self.space}")
            return np.array([int(part) for part in obs], dtype=np.int64)
        arr = np.asarray(obs).reshape(-1)
        if arr.size != len(self.sizes):
            raise ValueError(f"observation {obs!r} does not fit {self.space}")
        return arr.astype(np.int64)

    def encode(self, obs: Any) -> np.ndarray:
        """The one-hot float32 vector of one observation."""
        local = self._components(obs) - self.starts
        if np.any(local < 0) or np.any(local >= self.sizes):
            raise ValueError(f"observation {obs!r} is outside the observation space {self.space}")
        out = np.zeros(self.size, dtype=np.float32)
        out[self.offsets + local] = 1.0
        return out

    def encode_batch(self, observations: list[Any]) -> np.ndarray:
        """One-hot vectors of many observations, (len(observations), size) float32."""
        if len(observations) == 0:
            return np.zeros((0, self.size), dtype=np.float32)
        return np.stack([self.encode(obs) for obs in observations])


def one_hot_space(space: spaces.Space) -> spaces.Box:
    """The `Box` that `OneHotObservation` turns `space` into."""
    return OneHotEncoder(space).observation_space


class OneHotObservation(gym.ObservationWrapper):
    """Turn a Discrete / Tuple-of-Discrete / 1-D MultiDiscrete observation into a one-hot float32 `Box`.

    `Discrete(n)` gives `Box(0, 1, (n,))` with exactly one 1; `Tuple(Discrete(a), Discrete(b), ...)` and
    `MultiDiscrete([a, b, ...])` give `Box(0, 1, (a + b + ...,))` with one 1 in each component's block.
    The original space stays available as `original_observation_space`.

    :param env: an env with a tabular observation space
    """

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.encoder = OneHotEncoder(env.observation_space)
        self.original_observation_space = env.observation_space
        self.observation_space = self.encoder.observation_space

    def observation(self, observation: Any) -> np.ndarray:
        return self.encoder.encode(observation)


def one_hot_env(env: gym.Env, reward_scale: float = 1.0) -> gym.Env:
    """`env` as a deep algorithm of a comparison trains on it: one-hot observations, rewards times `reward_scale`.

    :param env: an env with a tabular observation space
    :param reward_scale: the factor of the training rewards (1.0: unchanged; the evaluation is never scaled)
    """
    wrapped: gym.Env = OneHotObservation(env)
    if reward_scale != 1.0:
        scale = float(reward_scale)
        wrapped = gym.wrappers.TransformReward(wrapped, lambda r: scale * cast(float, r))  # a reward is a number
    return wrapped
