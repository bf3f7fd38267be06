"""The model that dynamic programming works on: :class:`TabularModel` (sparse, read-only), and one Bellman backup.

Also :class:`DPResult`, what value and policy iteration return, and the check of a discount shared by them all.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp

_DENSE_LIMIT = 2**28  # bytes: the dense ``TabularModel.P_cont`` is only made for models up to this size
_PROB_TOL = 1e-6  # tolerance on sum_s' P(s' | s, a) == 1 when validating a model


def _frozen(array: np.ndarray) -> np.ndarray:
    """The array made read-only (in place), so a cached model can be shared safely."""
    array.setflags(write=False)
    return array


def _canonical_csr(matrix: Any, shape: tuple[int, int]) -> sp.csr_array:
    """``matrix`` as a float64 CSR array with sorted, unique, strictly positive entries and read-only buffers.

    Only positive entries are kept because the graph of a policy (which states it can reach) is read off the
    stored entries; a zero probability is no edge. Indices are int32 when they fit (faster products).
    """
    csr = sp.csr_array(matrix, dtype=np.float64, copy=True)
    if csr.shape != shape:
        raise ValueError(f"P_cont must have shape {shape}, got {csr.shape}")
    csr.sum_duplicates()
    csr.data[csr.data <= 0.0] = 0.0
    csr.eliminate_zeros()
    csr.sort_indices()
    index = np.int32 if max(shape[0], shape[1], csr.nnz) < 2**31 - 1 else np.int64
    csr = sp.csr_array((csr.data, csr.indices.astype(index), csr.indptr.astype(index)), shape=shape)
    csr.has_sorted_indices = True
    csr.has_canonical_format = True
    for buffer in (csr.data, csr.indices, csr.indptr):
        _frozen(buffer)
    return csr


class TabularModel:
    """Sparse, read-only form of a toy-text model: every DP sweep is one sparse matrix-vector product.

    ``P_csr`` is a scipy CSR array of shape (S * A, S): row ``s * A + a`` holds the probabilities of moving from
    ``s`` to ``s'`` under ``a`` *and continuing*. Transitions flagged ``terminated=True`` are left out because the
    value after termination is 0, so the row sums are the probability of not terminating. ``R[s, a]`` is the
    expected immediate reward (terminating transitions included).

    Built with ``TabularModel(P_cont, R)`` where ``P_cont`` is either that sparse (S * A, S) matrix or a dense
    (S, A, S) array; entries <= 0 are dropped (a zero probability is no edge of the policy graphs that
    undiscounted evaluation reads). ``P_cont`` as a dense (S, A, S) array is available too, made on first use,
    for models of at most 256 MiB; larger ones raise ``ValueError`` (use ``P_csr``).
    """

    __slots__ = ("_P_csr", "_R", "_P_cont", "_entry_rows")
    _P_csr: sp.csr_array
    _R: np.ndarray
    _P_cont: np.ndarray | None
    _entry_rows: np.ndarray | None

    def __init__(self, P_cont: Any, R: Any) -> None:
        reward = np.array(R, dtype=np.float64)
        if reward.ndim != 2:
            raise ValueError(f"R must have shape (S, A), got {reward.shape}")
        S, A = reward.shape
        if sp.issparse(P_cont):
            csr = _canonical_csr(P_cont, (S * A, S))
        else:
            dense = np.asarray(P_cont, dtype=np.float64)
            if dense.ndim != 3 or dense.shape[0] != dense.shape[2]:
                raise ValueError(f"P_cont must have shape (S, A, S), got {dense.shape}")
            if reward.shape != dense.shape[:2]:
                raise ValueError(f"R must have shape {dense.shape[:2]} to match P_cont, got {reward.shape}")
            csr = _canonical_csr(dense.reshape(S * A, S), (S * A, S))
        object.__setattr__(self, "_P_csr", csr)
        object.__setattr__(self, "_R", _frozen(reward))
        object.__setattr__(self, "_P_cont", None)
        object.__setattr__(self, "_entry_rows", None)

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError(f"TabularModel is read-only (cannot set {name!r})")

    @property
    def P_csr(self) -> sp.csr_array:
        """Continuation probabilities, (S * A, S) CSR: row ``s * A + a``, column ``s'`` (read-only buffers)."""
        return self._P_csr

    @property
    def R(self) -> np.ndarray:
        """Expected immediate reward, (S, A), read-only."""
        return self._R

    @property
    def n_states(self) -> int:
        """Number of states S."""
        return int(self._R.shape[0])

    @property
    def n_actions(self) -> int:
        """Number of actions A."""
        return int(self._R.shape[1])

    @property
    def P_cont(self) -> np.ndarray:
        """Dense, read-only (S, A, S) continuation probabilities, made on first use (small models only)."""
        dense = self._P_cont
        if dense is None:
            S, A = self.n_states, self.n_actions
            n_bytes = S * A * S * 8
            if n_bytes > _DENSE_LIMIT:
                raise ValueError(
                    f"the dense P_cont of this model ({S:,} states x {A} actions x {S:,} states) would take "
                    f"{n_bytes / 2**30:.1f} GiB; use the sparse TabularModel.P_csr (rows s * A + a) instead"
                )
            dense = _frozen(self._P_csr.toarray().reshape(S, A, S))
            object.__setattr__(self, "_P_cont", dense)
        return dense

    @property
    def entry_rows(self) -> np.ndarray:
        """Row (``s * A + a``) of each stored entry of ``P_csr``, for per-row reductions (made on first use)."""
        rows = self._entry_rows
        if rows is None:
            rows = _frozen(np.repeat(np.arange(self.n_states * self.n_actions), np.diff(self._P_csr.indptr)))
            object.__setattr__(self, "_entry_rows", rows)
        return rows

    def policy_rows(self, policy: np.ndarray) -> np.ndarray:
        """The row of ``P_csr`` (and of ``R.ravel()``) that each state uses under a deterministic policy."""
        return np.arange(self.n_states) * self.n_actions + policy

    def policy_matrix(self, policy: np.ndarray) -> sp.csr_array:
        """(S, S) continuation matrix ``P_pi`` of a deterministic policy."""
        return self._P_csr[self.policy_rows(policy)]


@dataclass(frozen=True, eq=False)
class DPResult:
    """Output of value / policy iteration: values, action values, a greedy policy and the sweep count."""

    V: np.ndarray  # (S,)
    Q: np.ndarray  # (S, A)
    policy: np.ndarray  # (S,) int64
    iterations: int


# What the DP functions accept: a TabularModel, a toy-text P mapping, or a Gymnasium env exposing one.
ModelLike = Any


def _check_gamma(gamma: float) -> float:
    gamma = float(gamma)
    if not 0.0 < gamma <= 1.0:  # also rejects nan
        raise ValueError(f"gamma must be in (0, 1], got {gamma}")
    return gamma


def _backup(model: TabularModel, V: np.ndarray, gamma: float) -> np.ndarray:
    """Q = R + gamma * P_cont @ V, as one sparse (S*A, S) @ (S,) product."""
    return model.R + gamma * (model.P_csr @ V).reshape(model.n_states, model.n_actions)
