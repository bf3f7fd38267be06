"""What the Q-table algorithms share: numpy views of their policy's tables, policy improvement, random draws.

`MonteCarloControl` and `OffPolicyMonteCarloControl` keep Q, the weights, the counts and the greedy actions as
torch buffers of a `TabularPolicy`; these are the numpy views users read, the greedy improvement after every
batch, and the block-wise generator calls that keep exploration cheap per step.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from sb3_mc.common.greedy import greedy_update, random_actions
from sb3_mc.common.random_streams import global_seed, policy_stream

__all__ = ["QTableViews"]

#: The attributes `_bind_tables` sets ("_c_flat": the cumulative weights' view of version 0.1.0's off-policy control).
TABLE_VIEWS = ("_q", "_n", "_greedy", "_q_flat", "_w_flat", "_n_flat", "_c_flat")


class QTableViews:
    """Mixin for a `TabularMonteCarlo` whose `policy` is a `TabularPolicy` (and whose `_rng` is its generator)."""

    policy: Any
    policy_class: Any
    policy_kwargs: dict[str, Any]
    observation_space: Any
    action_space: Any
    device: Any
    seed: int | None
    n_states: int
    n_actions: int
    _rng: np.random.Generator
    _last_update_changes: int

    @property
    def q_table(self) -> np.ndarray:
        """Q(s, a), (n_states, n_actions) float64; a view: writing to it changes the model."""
        return self.policy.q_values

    @property
    def visit_counts(self) -> np.ndarray:
        """Returns averaged into each Q(s, a), (n_states, n_actions) int64; a view."""
        return self.policy.counts

    @property
    def visited(self) -> np.ndarray:
        """Whether any return has reached the state, (n_states,) bool: elsewhere the greedy action is a guess."""
        return self.policy.visited

    @property
    def greedy_policy(self) -> np.ndarray:
        """The greedy action of every state (0-based), (n_states,) int64; a view."""
        return self.policy.greedy

    def _setup_q_tables(self, epsilon: float) -> None:
        """Build the policy's tables (for `_setup_model`): Q at `q_init`, a random greedy action in every state."""
        self.policy = self.policy_class(self.observation_space, self.action_space, **self.policy_kwargs)
        self.policy = self.policy.to(self.device)
        self.policy.seed(policy_stream(self.seed if self.seed is not None else global_seed()))
        self.policy.epsilon = float(epsilon)
        self.policy.greedy[:] = random_actions(self._rng, self.n_states, self.n_actions)
        self._bind_tables()

    def _bind_tables(self) -> None:
        """Keep the numpy views of the policy's tables at hand (again after `set_parameters` replaces them)."""
        self._reset_random_block()
        self._q = self.policy.q_values
        self._n = self.policy.counts
        self._greedy = self.policy.greedy
        self._q_flat = self._q.reshape(-1)
        self._w_flat = self.policy.weights.reshape(-1)
        self._n_flat = self._n.reshape(-1)

    def set_parameters(self, *args: Any, **kwargs: Any) -> None:
        super().set_parameters(*args, **kwargs)  # type: ignore[misc]
        self._bind_tables()

    def _excluded_save_params(self) -> list[str]:
        """The views are not saved beside the policy's tables: loading binds them anew."""
        return [*super()._excluded_save_params(), *TABLE_VIEWS]  # type: ignore[misc]

    def _switch_margin(self) -> float:
        """How much better another action must be to become the greedy one (0: the plain greedy policy)."""
        return 0.0

    def _improve(self, states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Make the policy greedy in `states` (see `greedy_update`: exact ties are broken at random, seeded);
        the states whose action changed and their old actions."""
        switch, new = greedy_update(self._q[states], self._greedy[states], self._switch_margin(), self._rng)
        changed = states[switch]
        old = self._greedy[changed]
        self._greedy[changed] = new
        self._last_update_changes = int(switch.sum())
        return changed, old

    _RANDOM_BLOCK = 256

    def _reset_random_block(self) -> None:
        self._block_u = np.empty((0, 0))
        self._block_pos = self._RANDOM_BLOCK

    def _random_block(self, n_envs: int) -> tuple[np.ndarray, np.ndarray]:
        """Uniform draws and random actions for the next steps, drawn in blocks (one generator call per block)."""
        if self._block_pos >= self._RANDOM_BLOCK or self._block_u.shape[1] != n_envs:
            shape = (self._RANDOM_BLOCK, n_envs)
            self._block_u = self._rng.random(shape)
            self._block_a = self._rng.integers(0, self.n_actions, shape)
            self._block_pos = 0
        row = self._block_pos
        self._block_pos += 1
        return self._block_u[row], self._block_a[row]
