"""`TabularPolicy`: where the Q table lives, with the visit counts and the greedy actions."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import BasePolicy

from envs.memory import check_fits
from sb3_mc.common.hyperparameters import check_finite, check_unit_interval
from sb3_mc.common.saved_tables import SavedTableKeys
from sb3_mc.common.tabular_spaces import StateIndexer, check_tabular_spaces
from sb3_mc.common.user_warnings import warn

# Q value, total weight and count of a state-action pair (float64, float64, int64); the greedy action adds 8 a state.
TABLE_BYTES_PER_PAIR = 24


class TabularPolicy(SavedTableKeys, BasePolicy):
    """A Q table (n_states x n_actions, float64), visit counts and the greedy action of every state.

    Beside the counts it keeps the total weight of the returns averaged into each entry (see `recency`).

    They are torch buffers (`q_tensor`, `weight_tensor`, `count_tensor`, `greedy_tensor`), so they travel in the
    policy's `state_dict` (under the keys `q_table`, `weight_table`, `visit_counts`, `greedy_actions`): SB3's
    `save`/`load`, `get_parameters`/`set_parameters` and `policy.save` carry them. The tables stay on the CPU and
    are also reachable as numpy views (`q_values`, `weights`, `counts`, `greedy`) that share their memory.

    The greedy action is kept as a table of its own, updated by the algorithm after each batch of
    episodes, so that ties are broken once and reproducibly rather than anew at every call.

    :param observation_space: Discrete, MultiDiscrete or Tuple of Discrete
    :param action_space: Discrete
    :param epsilon: probability of a uniformly random action when `predict(deterministic=False)`
    :param q_init: initial value of every Q entry
    """

    SAVED_KEYS = {
        "q_tensor": "q_table",
        "weight_tensor": "weight_table",
        "count_tensor": "visit_counts",
        "greedy_tensor": "greedy_actions",
    }
    q_tensor: th.Tensor  # the buffers registered in __init__
    weight_tensor: th.Tensor
    count_tensor: th.Tensor
    greedy_tensor: th.Tensor

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        epsilon: float = 0.0,
        q_init: float = 0.0,
        **kwargs: Any,
    ) -> None:
        check_tabular_spaces(observation_space, action_space)
        assert isinstance(action_space, spaces.Discrete)  # check_tabular_spaces made sure
        if kwargs:
            raise ValueError(f"TabularPolicy takes epsilon and q_init only; unexpected policy_kwargs {sorted(kwargs)}")
        epsilon = check_unit_interval("policy_kwargs epsilon", epsilon, low_open=False)
        q_init = check_finite("policy_kwargs q_init", q_init)
        indexer = StateIndexer(observation_space)
        n_actions = int(action_space.n)
        per_state = n_actions * TABLE_BYTES_PER_PAIR + 8
        check_fits(
            f"a Q table of {indexer.n_states:,} states x {n_actions} actions",
            indexer.n_states * per_state,
            per_state,
            "states (tabular methods keep an entry per state-action pair)",
        )
        super().__init__(observation_space, action_space, normalize_images=False)
        self.indexer = indexer
        self.n_states = self.indexer.n_states
        self.n_actions = n_actions
        self.action_start = int(action_space.start)
        self.epsilon = epsilon
        self.q_init = q_init
        self.register_buffer("q_tensor", th.full((self.n_states, self.n_actions), self.q_init, dtype=th.float64))
        self.register_buffer("weight_tensor", th.zeros((self.n_states, self.n_actions), dtype=th.float64))
        self.register_buffer("count_tensor", th.zeros((self.n_states, self.n_actions), dtype=th.int64))
        self.register_buffer("greedy_tensor", th.zeros(self.n_states, dtype=th.int64))
        self._rng = np.random.default_rng(int(np.random.randint(0, 2**31 - 1)))  # NumPy's global seed reaches it
        self._unvisited_warned = False

    # ------------------------------------------------------------------------------- numpy views
    @property
    def q_values(self) -> np.ndarray:
        return self.q_tensor.numpy()

    @property
    def weights(self) -> np.ndarray:
        return self.weight_tensor.numpy()

    @property
    def counts(self) -> np.ndarray:
        return self.count_tensor.numpy()

    @property
    def greedy(self) -> np.ndarray:
        return self.greedy_tensor.numpy()

    @property
    def visited(self) -> np.ndarray:
        """States any return has reached, (n_states,) bool."""
        return self.counts.sum(axis=1) > 0

    def seed(self, seed: int | np.random.SeedSequence | None) -> None:
        """Seed the generator used for epsilon-soft actions in `predict`."""
        self._rng = np.random.default_rng(seed)

    # ---------------------------------------------------------------------------------- acting
    def act(self, states: np.ndarray, deterministic: bool) -> np.ndarray:
        """Actions (0-based) for state indices: greedy, or epsilon-soft when not deterministic."""
        actions = self.greedy[states]
        if not deterministic and self.epsilon > 0.0:
            explore = self._rng.random(actions.shape) < self.epsilon
            if explore.any():
                actions = actions.copy()
                actions[explore] = self._rng.integers(0, self.n_actions, int(explore.sum()))
        return actions

    def predict(
        self,
        observation: Any,
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """SB3's predict, in numpy: shape `()` for one observation, `(n,)` for a batch; `state` comes back as given."""
        states, vectorized = self.indexer.index(observation)
        if not self._unvisited_warned:
            self._warn_if_unvisited(states)
        actions = self.act(states, deterministic) + self.action_start
        if not vectorized:
            return actions.reshape(()), state
        return actions, state

    def _warn_if_unvisited(self, states: np.ndarray) -> None:
        """Say once that an action was asked for a state no return has reached (its greedy action is a guess)."""
        counts = self.counts[states].sum(axis=1)
        if np.all(counts > 0):
            return
        self._unvisited_warned = True
        state = int(states[np.flatnonzero(counts == 0)[0]])
        warn(
            f"predict() was asked for the action of state {self.indexer.observation(state)!r} (index {state}), which "
            f"training never visited: its action ({int(self.greedy[state]) + self.action_start}) is a random guess "
            "(harmless if episodes end on entering it, or the env is never in it). "
            f"{int(np.count_nonzero(~self.visited))} of {self.n_states} states are unvisited (model.visited; terminal "
            "states and states the env never reaches count too); train longer, or randomise the starts "
            "(sb3_mc.ExploringStarts) so that every state the env can be in is visited",
        )

    def _predict(self, observation: th.Tensor, deterministic: bool = False) -> th.Tensor:  # type: ignore[override]
        # (SB3 allows a dict of tensors; a tabular observation is one tensor of state indices)
        states = observation.to(th.int64).reshape(-1).cpu().numpy()
        return th.as_tensor(self.act(states, deterministic) + self.action_start)

    def forward(self, obs: th.Tensor, deterministic: bool = True) -> th.Tensor:
        """Greedy (or epsilon-soft) actions for a tensor of state indices."""
        return self._predict(obs, deterministic)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        return {
            "observation_space": self.observation_space,
            "action_space": self.action_space,
            "epsilon": self.epsilon,
            "q_init": self.q_init,
        }
