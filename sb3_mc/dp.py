"""Dynamic-programming ground truth for tabular environments.

The Monte Carlo methods in this package are judged against exact values. For environments that expose a
Gymnasium toy-text model, ``env.unwrapped.P[s][a] = [(prob, next_state, reward, terminated), ...]``
(FrozenLake-v1, CliffWalking-v1, Taxi-v4, our grid world), this module turns the model into sparse arrays once
(one row of continuation probabilities per state-action pair, scipy CSR) and then computes optimal values and
policies (value / policy iteration) and the exact value of a given deterministic policy, including undiscounted
improper policies whose values may be infinite. Nothing of size S x S is ever allocated, so worlds of about a
million state-action pairs are solved in seconds; this repository's grid worlds are read straight from their
numpy tables (``env.layout``), without building the Python-object ``P``.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import breadth_first_order, connected_components
from scipy.sparse.linalg import splu, spsolve

from envs.grid_world import GridWorldEnv
from envs.layout import FREE, GridLayout
from envs.memory import check_fits
from envs.vec_env import GridWorldVecEnv

__all__ = [
    "DPResult",
    "TabularModel",
    "TIE_TOL",
    "greedy_policy",
    "optimal_actions",
    "policy_evaluation",
    "policy_iteration",
    "tabular_model",
    "value_iteration",
]

TIE_TOL = 1e-9  # actions within this of max_a Q(s, a) tie: each of them is optimal (greedy_policy takes the first)
_PROB_TOL = 1e-6  # tolerance on sum_s' P(s' | s, a) == 1 when validating a model
_LEAK_TOL = 1e-12  # a state "leaks" (can terminate) when its continuation mass is below 1 - _LEAK_TOL
_IMPROVE_TOL = 1e-12  # policy iteration switches an action only for a gain larger than this
_INF_SURROGATE = 1e12  # finite stand-in for +-inf / nan values when computing Q in policy iteration
_GRID_BYTES_PER_STATE = 800  # peak bytes per state while a grid's model is built (tracemalloc: 762), rounded up
_DENSE_LIMIT = 2**28  # bytes: the dense ``TabularModel.P_cont`` is only made for models up to this size
_DENSE_STATIONARY = 2000  # recurrent classes up to this size get their stationary law by dense least squares
_SWEEPS_BEFORE_EVALUATION = 200  # value iteration at gamma < 1 may evaluate its greedy policy after this many sweeps
_STABILITY_INTERVAL = 10  # ... when that policy is the same as this many sweeps before
_POLISH_TOL = 1e-6  # value iteration ends on the exact optimum found from its sweeps if that is this close (relative)
_POLISH_ROUNDS = 100  # ... by at most this many rounds of policy iteration

_MODEL_HINT = (
    "dynamic programming needs a Gymnasium toy-text model "
    "`env.unwrapped.P[s][a] = [(prob, next_state, reward, terminated), ...]` "
    "(Blackjack-v1 has none: sb3_mc.blackjack_model.blackjack_tabular_model() is its model)"
)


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
    (S, A, S) array (the former representation); entries <= 0 are dropped (a zero probability is no edge of the
    policy graphs that undiscounted evaluation reads). ``P_cont`` as a dense (S, A, S) array is still available,
    made on first use, for models of at most 256 MiB; larger ones raise ``ValueError`` (use ``P_csr``).
    """

    __slots__ = ("_P_csr", "_R", "_P_cont", "_entry_rows")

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
        if self._P_cont is None:
            S, A = self.n_states, self.n_actions
            n_bytes = S * A * S * 8
            if n_bytes > _DENSE_LIMIT:
                raise ValueError(
                    f"the dense P_cont of this model ({S:,} states x {A} actions x {S:,} states) would take "
                    f"{n_bytes / 2**30:.1f} GiB; use the sparse TabularModel.P_csr (rows s * A + a) instead"
                )
            dense = self._P_csr.toarray().reshape(S, A, S)
            object.__setattr__(self, "_P_cont", _frozen(dense))
        return self._P_cont

    @property
    def entry_rows(self) -> np.ndarray:
        """Row (``s * A + a``) of each stored entry of ``P_csr``, for per-row reductions (made on first use)."""
        if self._entry_rows is None:
            rows = np.repeat(np.arange(self.n_states * self.n_actions), np.diff(self._P_csr.indptr))
            object.__setattr__(self, "_entry_rows", _frozen(rows))
        return self._entry_rows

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


# --------------------------------------------------------------------------------------- model construction
def _index_set(container: Any, what: str) -> list[Any]:
    """Keys of a dict-like or indices of a list-like, for iterating a toy-text P level."""
    if isinstance(container, Mapping):
        return list(container.keys())
    if isinstance(container, Sequence) and not isinstance(container, (str, bytes)):
        return list(range(len(container)))
    raise ValueError(f"{what} must be a dict or a list, got {type(container).__name__}")


def _check_indices(keys: list[Any], expected: int, what: str) -> None:
    """Require the keys to be exactly 0..expected-1 (toy-text states / actions are contiguous ints)."""
    try:
        as_ints = sorted(operator.index(k) for k in keys)
    except TypeError:
        raise ValueError(f"{what} keys must be integers, got {keys!r}") from None
    if as_ints != list(range(expected)):
        raise ValueError(f"{what} must be indexed 0..{expected - 1}, got {keys!r}")


def _grid_layout(env_or_P: Any) -> GridLayout | None:
    """The layout of one of this repository's grid worlds whose ``P`` would be built from it, else None.

    Such a model is read from the layout's numpy tables (no Python-object ``P``, which is slow and large for big
    grids). Not when ``P`` was set or already built (then ``P`` is what counts), nor for subclasses that
    redefine ``P``.
    """
    if isinstance(env_or_P, GridLayout):
        return env_or_P
    inner = getattr(env_or_P, "unwrapped", env_or_P)
    if isinstance(inner, GridWorldVecEnv) and type(inner).P is GridWorldVecEnv.P:
        inner = inner._proto  # its P is that of the env all copies share
    if not isinstance(inner, GridWorldEnv) or type(inner).P is not GridWorldEnv.P:
        return None
    if vars(inner).get("_model") is not None:
        return None
    return inner.layout


def _extract_P(env_or_P: Any) -> Any:
    """Return the toy-text P mapping of an env (through any wrappers), or the argument if it is a P."""
    if isinstance(env_or_P, Mapping) or (isinstance(env_or_P, Sequence) and not isinstance(env_or_P, (str, bytes))):
        return env_or_P
    inner = getattr(env_or_P, "unwrapped", env_or_P)
    P = getattr(inner, "P", None)
    if P is None and hasattr(env_or_P, "num_envs"):
        raise ValueError(
            f"{type(env_or_P).__name__} does not give its envs' model here (a SubprocVecEnv's envs live in other "
            f"processes): pass the env id or one env made with gym.make; {_MODEL_HINT}"
        )
    if P is None:
        spec = getattr(env_or_P, "spec", None)
        name = getattr(spec, "id", None) or type(inner).__name__
        raise ValueError(f"environment {name!r} has no model (no `unwrapped.P`): {_MODEL_HINT}")
    return P


def _merged_csr(rows: np.ndarray, cols: np.ndarray, probs: np.ndarray, shape: tuple[int, int]) -> sp.csr_array:
    """CSR of the (row, col, prob) entries, duplicates summed in the order given (as ``+=`` would)."""
    keys = rows.astype(np.int64) * shape[1] + cols
    unique, inverse = np.unique(keys, return_inverse=True)
    summed = np.bincount(inverse.ravel(), weights=probs, minlength=unique.size)
    return sp.csr_array((summed, (unique // shape[1], unique % shape[1])), shape=shape)


def _model_from_P(P: Any) -> TabularModel:
    """Validate a toy-text ``P`` and collect it into a :class:`TabularModel` (the only Python loop over P)."""
    state_keys = _index_set(P, "P")
    n_states = len(state_keys)
    if n_states == 0:
        raise ValueError("P has no states")
    _check_indices(state_keys, n_states, "P (states)")
    first = P[min(state_keys, key=operator.index)]
    n_actions = len(_index_set(first, "P[0]"))
    if n_actions == 0:
        raise ValueError("state 0 has no actions")

    entry_rows: list[int] = []  # per entry: the row s * A + a, its probability, reward and continuation
    entry_probs: list[float] = []
    entry_rewards: list[float] = []
    entry_next: list[int] = []
    entry_continues: list[bool] = []
    for s_key in state_keys:
        s = operator.index(s_key)
        actions = P[s_key]
        action_keys = _index_set(actions, f"P[{s}]")
        if len(action_keys) != n_actions:
            raise ValueError(f"state {s} has {len(action_keys)} actions, expected {n_actions} (as state 0)")
        _check_indices(action_keys, n_actions, f"P[{s}] (actions)")
        for a_key in action_keys:
            a = operator.index(a_key)
            row = s * n_actions + a
            transitions = actions[a_key]
            if not isinstance(transitions, Sequence) or isinstance(transitions, (str, bytes)):
                raise ValueError(f"P[{s}][{a}] must be a list of (prob, next_state, reward, terminated)")
            total = 0.0
            for entry in transitions:
                try:
                    prob, next_state, rew, terminated = entry
                    prob = float(prob)
                    rew = float(rew)
                    next_state = operator.index(next_state)
                except (TypeError, ValueError):
                    raise ValueError(
                        f"P[{s}][{a}] entry {entry!r} is not (prob, next_state: int, reward, terminated)"
                    ) from None
                if not (math.isfinite(prob) and prob >= 0.0):
                    raise ValueError(f"P[{s}][{a}] has invalid probability {prob} (state {s}, action {a})")
                if not 0 <= next_state < n_states:
                    raise ValueError(
                        f"P[{s}][{a}] has next state {next_state} out of range [0, {n_states}) (state {s}, action {a})"
                    )
                if not math.isfinite(rew):
                    raise ValueError(f"P[{s}][{a}] has non-finite reward {rew} (state {s}, action {a})")
                total += prob
                entry_rows.append(row)
                entry_probs.append(prob)
                entry_rewards.append(rew)
                entry_next.append(next_state)
                entry_continues.append(not terminated)
            if abs(total - 1.0) > _PROB_TOL:
                raise ValueError(f"probabilities of P[{s}][{a}] sum to {total:.6g}, not 1 (state {s}, action {a})")

    rows = np.array(entry_rows, dtype=np.int64)
    probs = np.array(entry_probs, dtype=np.float64)
    n_rows = n_states * n_actions
    # bincount adds in entry order, so R is bit for bit the sum prob * reward taken entry by entry
    reward = np.bincount(rows, weights=probs * np.array(entry_rewards, dtype=np.float64), minlength=n_rows)
    cont = np.array(entry_continues, dtype=bool)
    nxt = np.array(entry_next, dtype=np.int64)
    p_csr = _merged_csr(rows[cont], nxt[cont], probs[cont], (n_rows, n_states))
    return TabularModel(p_csr, reward.reshape(n_states, n_actions))


def _model_from_layout(layout: GridLayout) -> TabularModel:
    """The model of a grid world from its tables, equal bit for bit to the one read from its ``P``.

    ``layout.transition_model()`` gives a free cell's action ``a`` one outcome per executed move ``d`` with
    ``transition[a, d] > 0`` (next state ``move[s, d]``, the reward and terminal flag of that cell) and makes
    terminal and obstacle cells absorbing with reward 0. The same is done here with array operations: R summed
    over the moves in order, and moves that end in the same cell merged in order.
    """
    S, A = layout.n_states, 4
    check_fits(
        f"the dynamic-programming model of the {layout.rows}x{layout.cols} grid ({S:,} states)",
        S * _GRID_BYTES_PER_STATE,
        _GRID_BYTES_PER_STATE,
        "states (rows * cols) for dynamic programming",
    )
    free = layout.kind == FREE
    move = layout.move.astype(np.int64)  # (S, 4): next state per executed move
    cont_cell = ~layout.is_terminal
    reward = np.zeros((S, A))
    probs = np.zeros((S, A, 4))
    for a in range(A):
        for d in np.flatnonzero(layout.transition[a] > 0.0):
            p = float(layout.transition[a, d])
            reward[:, a] += p * layout.reward_of[move[:, d]]
            probs[:, a, d] = np.where(free & cont_cell[move[:, d]], p, 0.0)
    reward[~free] = 0.0
    nxt = np.broadcast_to(move[:, None, :], (S, A, 4))
    for d in range(1, 4):  # merge a move into the first earlier move that lands in the same cell
        merged = np.zeros((S, A), dtype=bool)
        for e in range(d):
            hit = ~merged & (nxt[..., e] == nxt[..., d])
            probs[..., e] = np.where(hit, probs[..., e] + probs[..., d], probs[..., e])
            merged |= hit
        probs[..., d] = np.where(merged, 0.0, probs[..., d])
    keep = probs.reshape(S * A, 4) > 0.0
    indptr = np.concatenate([[0], np.cumsum(keep.sum(axis=1))])
    matrix = sp.csr_array((probs.reshape(S * A, 4)[keep], nxt.reshape(S * A, 4)[keep], indptr), shape=(S * A, S))
    return TabularModel(matrix, reward)


def _env_of(env_or_P: Any) -> Any:
    """An env id made with ``gym.make`` (``module:Id`` too), a DummyVecEnv's first env, else the argument."""
    if isinstance(env_or_P, str):
        import gymnasium as gym

        from sb3_mc.common.env_ids import env_spec, qualified_id

        env_spec(env_or_P)  # imports the id's module; gymnasium's error names an unknown id
        return gym.make(qualified_id(env_or_P))
    envs = getattr(env_or_P, "envs", None)
    if hasattr(env_or_P, "num_envs") and isinstance(envs, list) and envs:
        return envs[0]
    return env_or_P


def tabular_model(env_or_P: Any) -> TabularModel:
    """Build a validated sparse :class:`TabularModel` from a toy-text env or its ``P`` mapping.

    Accepts a Gymnasium env (``env.unwrapped.P`` is used, so wrappers such as TimeLimit are fine), its id (made
    with ``gym.make``), a DummyVecEnv of it (its first env; all of a DummyVecEnv's envs share one model), the ``P``
    mapping itself (dict of dicts or list of lists of ``(prob, next_state, reward, terminated)`` tuples), or
    an existing ``TabularModel`` (returned as is). This repository's grid worlds (``envs.GridWorldEnv``, through
    wrappers, and ``envs.GridWorldVecEnv``) are read from their layout's numpy tables instead, which gives the
    same model without building ``P``; a ``P`` that was set on the env is read as any other.

    Raises:
        ValueError: the env has no model, or ``P`` is malformed (missing actions, negative probabilities,
            probabilities not summing to 1 within 1e-6, next states out of range); the message names the
            offending state and action.
    """
    if isinstance(env_or_P, TabularModel):
        return env_or_P
    env_or_P = _env_of(env_or_P)
    layout = _grid_layout(env_or_P)
    if layout is not None:
        return _model_from_layout(layout)
    return _model_from_P(_extract_P(env_or_P))


# -------------------------------------------------------------------------------------------- sweeps
def _check_gamma(gamma: float) -> float:
    gamma = float(gamma)
    if not 0.0 < gamma <= 1.0:  # also rejects nan
        raise ValueError(f"gamma must be in (0, 1], got {gamma}")
    return gamma


def _backup(model: TabularModel, V: np.ndarray, gamma: float) -> np.ndarray:
    """Q = R + gamma * P_cont @ V, as one sparse (S*A, S) @ (S,) product."""
    return model.R + gamma * (model.P_csr @ V).reshape(model.n_states, model.n_actions)


class _Sweeper:
    """The backup of value iteration's sweeps, made cheaper: gamma folded into the matrix, R added in place."""

    def __init__(self, model: TabularModel, gamma: float) -> None:
        P = model.P_csr
        self.P_gamma = P if gamma == 1.0 else sp.csr_array((P.data * gamma, P.indices, P.indptr), shape=P.shape)
        self.R_flat = model.R.ravel()
        self.shape = model.R.shape

    def __call__(self, V: np.ndarray) -> np.ndarray:
        """Q (S, A) of V."""
        x = self.P_gamma @ V
        x += self.R_flat
        return x.reshape(self.shape)


def _row_max(Q: np.ndarray) -> np.ndarray:
    """``Q.max(axis=1)`` (nan propagates), column by column when there are few actions: several times faster."""
    if Q.shape[1] > 16:
        return Q.max(axis=1)
    best = Q[:, 0].copy()
    for a in range(1, Q.shape[1]):
        np.maximum(best, Q[:, a], out=best)
    return best


def optimal_actions(Q: np.ndarray, tol: float = TIE_TOL) -> np.ndarray:
    """Which actions are optimal: a bool (S, A) array, True where ``Q`` is within ``tol`` of its row maximum.

    With ``Q`` = Q*, every action of a tie counts (the open cells of a large grid can have two), where
    ``greedy_policy`` shows one of them. ``nan`` entries count as ``-inf`` (so a row of them all ties).
    """
    Q = np.asarray(Q, dtype=np.float64)
    if Q.ndim != 2 or Q.shape[1] == 0:
        raise ValueError(f"Q must have shape (S, A) with A >= 1, got {Q.shape}")
    if np.isnan(Q).any():
        Q = np.where(np.isnan(Q), -np.inf, Q)
    return Q >= (_row_max(Q) - tol)[:, None]


def greedy_policy(Q: np.ndarray, tol: float = TIE_TOL) -> np.ndarray:
    """Greedy policy of ``Q`` with reproducible tie-breaking.

    For each state, picks the lowest action index whose value is within ``tol`` of the row maximum, so
    floating-point noise between (near-)tied actions never changes the result. ``nan`` entries are treated
    as ``-inf``. Returns an int64 array of shape (S,).
    """
    return np.argmax(optimal_actions(Q, tol), axis=1).astype(np.int64)


def greedy_policy_that_ends(model: TabularModel, Q: np.ndarray, tol: float = TIE_TOL) -> np.ndarray:
    """A greedy policy of ``Q`` whose ties are broken towards the end of the episode (for gamma = 1).

    At gamma = 1 a zero-reward loop ties with the way out: in FrozenLake without slips, bumping into a wall has
    the same optimal value as moving on, and the lowest-index tie (:func:`greedy_policy`) can then loop forever,
    a policy worth 0 beside V* = 1. Here every state takes a near-best action (within ``tol``) that can lead, with
    positive probability, nearer the end: rank 0 are the states with a near-best action that can terminate,
    rank k + 1 those with one that can reach rank k. Such a policy ends with probability 1 wherever a near-best
    way to the end exists, so its value is V* there. States without one keep the lowest-index tie.
    """
    Q = np.asarray(Q, dtype=np.float64)
    tied = optimal_actions(Q, tol)
    S, A = tied.shape
    policy = np.argmax(tied, axis=1).astype(np.int64)
    P = model.P_csr
    ends = tied & (np.asarray(P.sum(axis=1)).reshape(S, A) < 1.0 - 1e-12)
    ranked = ends.any(axis=1)
    policy[ranked] = np.argmax(ends[ranked], axis=1)
    frontier = ranked.copy()
    while frontier.any():
        nearer = tied & ((P @ frontier.astype(np.float64)).reshape(S, A) > 0.0) & ~ranked[:, None]
        frontier = nearer.any(axis=1)
        policy[frontier] = np.argmax(nearer[frontier], axis=1)
        ranked |= frontier
    return policy


def _improved_policy(Q: np.ndarray, policy: np.ndarray | None) -> np.ndarray:
    """Policy iteration's improvement step: switch where the best action gains more than 1e-12 (relative).

    The new action is the lowest index within 1e-12 of the best; other states keep theirs. ``None`` (no policy
    yet) gives the greedy policy of ``Q`` at that tolerance.
    """
    if policy is None:
        return greedy_policy(Q, tol=_IMPROVE_TOL)
    current = Q[np.arange(Q.shape[0]), policy]
    threshold = _IMPROVE_TOL * np.maximum(1.0, np.abs(current))
    improve = _row_max(Q) > current + threshold
    if not improve.any():
        return policy
    return np.where(improve, greedy_policy(Q, tol=_IMPROVE_TOL), policy).astype(np.int64)


def _evaluation_jump(
    model: TabularModel, V: np.ndarray, Q: np.ndarray, policy: np.ndarray | None, gamma: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """(V, Q, policy) moved to the exact value of the improved greedy policy of ``Q``; unchanged if it is the same.

    The improvement is policy iteration's (switch only for a gain above 1e-12), so that successive jumps cannot
    cycle between near-tied policies.
    """
    improved = _improved_policy(Q, policy)
    if improved is policy:
        return V, Q, policy
    V_pi = _evaluate(model, improved, gamma)[0]
    return V_pi, _backup(model, V_pi, gamma), improved


def _polished(model: TabularModel, V: np.ndarray, gamma: float, tol: float, known: tuple | None) -> np.ndarray:
    """The optimum to rounding, found from converged sweeps ``V`` by policy iteration from their greedy policy.

    Sweeps stop within about ``tol`` times the horizon of the optimum, and their greedy policy may miss a near
    tie. Policy iteration from that policy (or from the improvement of ``known = (policy, its value)``, the last
    evaluation jump's, which saves a solve when nothing improves) usually stops at once. Its V replaces the
    sweeps' V when it is finite, within 1e-6 (relative) of it and a Bellman fixed point to ``tol``: so at
    gamma = 1, where several fixed points can exist, the one the sweeps reached is what is returned.
    """
    # greedy at 1e-12, not 1e-9: near-ties that lose would cost rounds; from a jump's policy, its improvement
    start = _improved_policy(_backup(model, V, gamma), None if known is None else known[0])
    if known is not None and start is not known[0]:
        known = None
    found = _policy_iteration_rounds(model, start, gamma, _POLISH_ROUNDS, known)
    if found is None:
        return V
    V_pi, Q = found[0], found[1]
    if not np.isfinite(V_pi).all() or np.abs(V_pi - V).max() > _POLISH_TOL * max(1.0, float(np.abs(V).max())):
        return V
    return V_pi if float(np.abs(_row_max(Q) - V_pi).max()) < tol else V


def value_iteration(
    env_or_model: ModelLike, gamma: float = 1.0, tol: float = 1e-10, max_iterations: int = 100_000
) -> DPResult:
    """Optimal values by value iteration, starting from V = 0.

    Each sweep is ``Q = R + gamma * P_cont @ V; V = max_a Q`` (one sparse product); it stops once
    ``max |V_new - V| < tol``. ``iterations`` counts the sweeps. The sweeps' V is then polished: policy iteration
    from its greedy policy (exact sparse solves; usually one round) gives the optimum to rounding, which replaces
    V when it is finite, within 1e-6 (relative) of V and a Bellman fixed point to ``tol``. So V is exact, not only
    within about ``tol`` times the horizon. ``Q`` is recomputed from the final ``V`` and the policy is
    ``greedy_policy(Q)``, at ``gamma == 1`` :func:`greedy_policy_that_ends` (a tie with a zero-reward loop would
    otherwise be taken and never end).

    At ``gamma < 1``, when 200 sweeps have not converged (large worlds, gamma near 1, where plain sweeps would
    need thousands), the greedy policy is compared every 10 sweeps; once it is the same as 10 sweeps before,
    V jumps to the exact value of that policy (a sparse solve; actions switch as in policy iteration, only for
    a gain above 1e-12) and the sweeps go on from there: modified policy iteration under value iteration's
    stopping rule. After the first jump, jumps and sweeps only raise V towards the optimum, and the sweeps stop
    on it, usually right after the jump to an optimal policy.

    At ``gamma == 1`` there are no jumps. The sweeps converge when terminating is always possible and never
    worth avoiding (e.g. FrozenLake, CliffWalking); otherwise a RuntimeError is raised after ``max_iterations``
    sweeps. Caveat at ``gamma == 1`` with rewards of both signs: a zero-reward self-sustaining cycle can make VI
    settle on a Bellman fixed point that no policy achieves (then the sweeps' V is returned as it is);
    :func:`policy_iteration` (exact evaluation) is safer there.
    """
    gamma = _check_gamma(gamma)
    if not tol > 0:
        raise ValueError(f"tol must be > 0, got {tol}")
    if max_iterations < 1:
        raise ValueError(f"max_iterations must be >= 1, got {max_iterations}")
    model = tabular_model(env_or_model)
    sweep = _Sweeper(model, gamma)
    V = np.zeros(model.n_states)
    policy: np.ndarray | None = None  # the policy of the last evaluation jump
    known: tuple[np.ndarray, np.ndarray] | None = None  # that policy and its exact value
    last_greedy: np.ndarray | None = None  # the greedy policy at the last stability check
    iterations = 0
    delta = math.inf
    while not delta < tol:  # also keeps going (until max_iterations) on nan
        if iterations == max_iterations:
            raise RuntimeError(
                f"value iteration did not converge within {max_iterations} iterations "
                f"(last max |V_new - V| = {delta:.3g}, gamma = {gamma}); "
                "values may be unbounded at gamma = 1, try gamma < 1"
            )
        Q = sweep(V)
        if gamma < 1.0 and iterations >= _SWEEPS_BEFORE_EVALUATION and iterations % _STABILITY_INTERVAL == 0:
            greedy = greedy_policy(Q)
            if last_greedy is not None and np.array_equal(greedy, last_greedy):
                V, Q, jumped = _evaluation_jump(model, V, Q, policy, gamma)
                if jumped is not policy:
                    policy, known = jumped, (jumped, V)
            last_greedy = greedy
        V_new = _row_max(Q)
        delta = float(np.max(np.abs(V_new - V)))
        V = V_new
        iterations += 1
    V = _polished(model, V, gamma, tol, known)
    Q = _backup(model, V, gamma)
    policy = greedy_policy_that_ends(model, Q) if gamma == 1.0 else greedy_policy(Q)
    return DPResult(V=V, Q=Q, policy=policy, iterations=iterations)


# ------------------------------------------------------------------------------- exact policy evaluation
def _identity(n: int) -> sp.csr_array:
    """The n x n identity as a CSR array (``scipy.sparse.eye_array`` needs scipy 1.12)."""
    return sp.csr_array((np.ones(n), np.arange(n), np.arange(n + 1)), shape=(n, n))


def _solve(matrix: sp.sparray, rhs: np.ndarray) -> np.ndarray:
    """x with ``matrix @ x = rhs`` for a non-singular M-matrix (``I - gamma P`` on transient states), by sparse LU.

    Such a matrix needs no pivoting (elimination keeps it an M-matrix), so its diagonal is kept and one minimum
    degree ordering of ``A^T + A`` serves rows and columns: several times less fill-in on grid worlds.
    """
    lu = splu(sp.csc_array(matrix), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True})
    return lu.solve(rhs)


def _reaches(reverse: sp.csr_array, target: np.ndarray) -> np.ndarray:
    """Mask of states with a path (of length >= 0) to some state of ``target``.

    ``reverse`` is the transposed adjacency (row ``j`` lists the states that move to ``j``); one breadth-first
    search from a virtual node linked to every target state covers all targets at once.
    """
    S = target.size
    sources = np.flatnonzero(target)
    if sources.size in (0, S):
        return target.copy()
    indptr = np.concatenate([reverse.indptr, [reverse.indptr[-1] + sources.size]])
    indices = np.concatenate([reverse.indices, sources])
    graph = sp.csr_array((np.ones(indices.size), indices, indptr), shape=(S + 1, S + 1))
    order = breadth_first_order(graph, S, directed=True, return_predecessors=False)
    reached = np.zeros(S + 1, dtype=bool)
    reached[order] = True
    return reached[:S]


def _recurrent_classes(P_pi: sp.csr_array, leak: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(recurrent mask, class label per state) of the never-terminating closed classes of ``P_pi``.

    A recurrent class is a strongly connected component that no edge leaves and that holds no leak state: from
    it the chain can never terminate. (These are the recurrent classes of the closed set of states that cannot
    reach any leak state.)
    """
    n_labels, labels = connected_components(P_pi, directed=True, connection="strong")
    coo = P_pi.tocoo()
    leaving = labels[coo.row] != labels[coo.col]
    open_class = np.zeros(n_labels, dtype=bool)
    open_class[labels[coo.row[leaving]]] = True
    open_class[labels[leak]] = True
    return ~open_class[labels], labels


def _stationary_mean(P_class: sp.csr_array, r: np.ndarray) -> float:
    """Mean reward per step of an irreducible chain under its stationary distribution."""
    k = r.size
    if k <= _DENSE_STATIONARY:
        system = np.vstack([P_class.toarray().T - np.eye(k), np.ones((1, k))])
        rhs = np.zeros(k + 1)
        rhs[-1] = 1.0
        stationary = np.linalg.lstsq(system, rhs, rcond=None)[0]
    else:  # one balance equation is redundant: the last one is replaced by the normalisation
        balance = sp.coo_array(P_class.T - _identity(k))
        keep = balance.row != k - 1
        rows = np.concatenate([balance.row[keep], np.full(k, k - 1)])
        cols = np.concatenate([balance.col[keep], np.arange(k)])
        data = np.concatenate([balance.data[keep], np.ones(k)])
        rhs = np.zeros(k)
        rhs[-1] = 1.0
        stationary = spsolve(sp.csc_array((data, (rows, cols)), shape=(k, k)), rhs)
    return float(stationary @ r)


def _class_values(P_pi: sp.csr_array, R_pi: np.ndarray, recurrent: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """Undiscounted total reward of each recurrent state's class (0 off the recurrent states).

    0 for classes with only zero rewards, ``+inf`` / ``-inf`` when the class has nonzero rewards and a positive /
    negative mean reward under its stationary distribution (the total grows linearly), and ``nan`` when rewards
    are nonzero but average to zero (the partial sums oscillate instead of converging).
    """
    values = np.zeros(R_pi.size)
    rec = np.flatnonzero(recurrent)
    if rec.size == 0:
        return values
    rec_labels, r = labels[rec], R_pi[rec]
    n_labels = int(labels.max()) + 1
    has_pos = np.bincount(rec_labels, weights=r > 0, minlength=n_labels) > 0
    has_neg = np.bincount(rec_labels, weights=r < 0, minlength=n_labels) > 0
    class_value = np.where(has_pos, math.inf, 0.0)
    class_value[has_neg] = -math.inf
    mixed = np.flatnonzero(has_pos & has_neg)
    if mixed.size:
        order = np.argsort(rec_labels, kind="stable")
        bounds = np.searchsorted(rec_labels[order], np.stack([mixed, mixed + 1]))
        for label, lo, hi in zip(mixed.tolist(), bounds[0].tolist(), bounds[1].tolist(), strict=True):
            members = rec[order[lo:hi]]
            mean = _stationary_mean(P_pi[members][:, members], R_pi[members])
            scale = float(np.abs(R_pi[members]).max())
            class_value[label] = math.nan if abs(mean) <= 1e-9 * scale else math.copysign(math.inf, mean)
    values[rec] = class_value[rec_labels]
    return values


def _undiscounted_policy_values(P_pi: sp.csr_array, R_pi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact expected total reward of a Markov reward process with sub-stochastic transitions P_pi.

    Returns ``(V, V_surrogate)``. ``V`` is exact (may hold +-inf / nan, see :func:`policy_evaluation`).
    ``V_surrogate`` equals ``V`` where it is finite; elsewhere it is the value obtained when entering an
    infinite (or nan) recurrent class pays a one-off +-1e12 (nan -> -1e12) instead, which is finite and
    still graded by the probability of ending up there (used by policy iteration).
    """
    S = R_pi.size
    leak = np.asarray(P_pi.sum(axis=1)).ravel() < 1.0 - _LEAK_TOL
    recurrent, labels = _recurrent_classes(P_pi, leak)
    V = _class_values(P_pi, R_pi, recurrent, labels)
    if recurrent.any() and not np.isfinite(V[recurrent]).all():
        reverse = sp.csr_array(P_pi.T)
        reach_neg = _reaches(reverse, recurrent & (V == -np.inf))
        reach_pos = _reaches(reverse, recurrent & (V == np.inf))
        reach_nan = _reaches(reverse, recurrent & np.isnan(V))
    else:
        reach_neg = reach_pos = reach_nan = np.zeros(S, dtype=bool)
    V_sur = _finite_surrogate(V)
    # Every non-recurrent state is transient (it terminates or enters a recurrent class with
    # probability 1), so linear systems restricted to non-recurrent states are non-singular.
    # Finite states come first: their successors are finite states or zero-reward classes (value 0).
    # Solving them separately keeps them exact (no 1e12 constants in their system).
    finite = ~(recurrent | reach_neg | reach_pos | reach_nan)
    infinite = ~(recurrent | finite)
    for block in (finite, infinite):
        if block.any():
            idx = np.flatnonzero(block)
            rhs = R_pi[idx] + (P_pi @ np.where(block, 0.0, V_sur))[idx]
            P_block = P_pi if idx.size == S else P_pi[idx][:, idx]
            V_sur[idx] = _solve(_identity(idx.size) - P_block, rhs)
    V[finite] = V_sur[finite]
    V[reach_neg] = -np.inf
    V[reach_pos] = np.inf
    V[reach_nan | (reach_neg & reach_pos)] = np.nan
    return V, V_sur


def _check_policy(model: TabularModel, policy: np.ndarray) -> np.ndarray:
    """Validate a deterministic policy (S action indices) and return it as int64."""
    S, A = model.n_states, model.n_actions
    policy_arr = np.asarray(policy)
    if policy_arr.shape != (S,):
        raise ValueError(f"policy must have shape ({S},), got {policy_arr.shape}")
    if not np.issubdtype(policy_arr.dtype, np.integer):
        if not (np.issubdtype(policy_arr.dtype, np.floating) and np.all(policy_arr == np.round(policy_arr))):
            raise ValueError(f"policy must contain integer action indices, got dtype {policy_arr.dtype}")
    policy_arr = policy_arr.astype(np.int64)
    bad = np.flatnonzero((policy_arr < 0) | (policy_arr >= A))
    if bad.size:
        s = int(bad[0])
        raise ValueError(f"policy action {policy_arr[s]} at state {s} is out of range [0, {A})")
    return policy_arr


def _check_probabilities(model: TabularModel, policy: np.ndarray) -> np.ndarray:
    """Validate a stochastic policy (S, A) of action probabilities and return it as float64."""
    S, A = model.n_states, model.n_actions
    probs = np.asarray(policy, dtype=np.float64)
    if probs.shape != (S, A):
        raise ValueError(f"a policy of action probabilities must have shape ({S}, {A}), got {probs.shape}")
    bad = np.flatnonzero(~np.isfinite(probs).all(axis=1) | (probs < 0).any(axis=1))
    if bad.size == 0:
        bad = np.flatnonzero(np.abs(probs.sum(axis=1) - 1.0) > _PROB_TOL)
    if bad.size:
        s = int(bad[0])
        raise ValueError(
            f"the action probabilities of state {s} are {probs[s].tolist()}: each row must be >= 0 and sum to 1"
        )
    return probs


def _evaluate(model: TabularModel, policy: np.ndarray, gamma: float) -> tuple[np.ndarray, np.ndarray]:
    """(exact V, finite surrogate of V) of a validated policy: S actions, or (S, A) action probabilities."""
    if policy.ndim == 2:
        S, A = policy.shape
        mix = sp.csr_array((policy.ravel(), (np.repeat(np.arange(S), A), np.arange(S * A))), shape=(S, S * A))
        P_pi = sp.csr_array(mix @ model.P_csr)
        R_pi = (policy * model.R).sum(axis=1)
    else:
        rows = model.policy_rows(policy)
        P_pi = model.P_csr[rows]
        R_pi = model.R.ravel()[rows]
    if gamma < 1.0:
        V = _solve(_identity(model.n_states) - gamma * P_pi, R_pi)
        return V, V
    return _undiscounted_policy_values(P_pi, R_pi)


def policy_evaluation(env_or_model: ModelLike, policy: np.ndarray, gamma: float = 1.0) -> np.ndarray:
    """Exact value V (S,) of a deterministic policy (array of S action indices) or of a stochastic one ((S, A)
    action probabilities, each row summing to 1: e.g. the equiprobable random policy, or an epsilon-soft one).

    ``gamma < 1``: solves ``(I - gamma P_pi) V = R_pi`` with a sparse LU (``scipy.sparse.linalg.spsolve``).

    ``gamma == 1``: the policy may be improper (never terminate from some states, e.g. "always LEFT"
    bumping into a wall forever), so the value is the expected total reward computed exactly from the
    structure of the support graph of ``P_pi`` (sparse graph algorithms, no S x S array):

    1. "Leak" states have continuation mass ``< 1 - 1e-12`` (they can terminate). ``Z`` = states that cannot
       reach any leak state: a closed set that never terminates. States outside ``Z`` can terminate.
    2. Inside ``Z``, the recurrent classes (closed communicating classes: strongly connected components that no
       edge leaves) are found. A class whose rewards are all 0 has value 0. Otherwise its rewards accumulate
       forever: ``-inf`` if they are all <= 0, ``+inf`` if all >= 0; with mixed signs the sign of the stationary
       mean reward decides, and ``nan`` is returned when that mean is 0 (the partial sums oscillate, no limit).
    3. Every state that reaches (with positive probability, via the graph) a class of value ``-inf`` /
       ``+inf`` / ``nan`` gets that value; if it reaches several kinds it gets ``nan`` (``inf - inf``).
       This covers states that only *may* fall into a bad class, e.g. with probability 0.5.
    4. All remaining states (the "proper" ones, the transient states of ``Z`` and the states that can only
       reach zero-reward classes) have finite values: their successors are either among themselves or in
       zero-value classes, so the linear system restricted to them is non-singular and is solved exactly.

    Compared with the simpler rule "every state of Z that can reach a nonzero reward is infinite", step 2
    also gets transient rewards inside ``Z`` right (e.g. ``z --(-1)--> w`` with ``w`` looping at reward 0
    gives ``V(z) = -1``, not ``-inf``).

    Raises:
        ValueError: bad gamma, policy shape not (S,) nor (S, A), non-integer or out-of-range actions, probabilities
        that are negative, not finite or do not sum to 1.
    """
    gamma = _check_gamma(gamma)
    model = tabular_model(env_or_model)
    if np.ndim(policy) == 2:
        return _evaluate(model, _check_probabilities(model, policy), gamma)[0]
    return _evaluate(model, _check_policy(model, policy), gamma)[0]


# ------------------------------------------------------------------------------------- policy iteration
def _finite_surrogate(V: np.ndarray) -> np.ndarray:
    """Replace +-inf by +-1e12 and nan by -1e12 so that 0 * inf cannot create nan in a backup."""
    return np.nan_to_num(V, nan=-_INF_SURROGATE, posinf=_INF_SURROGATE, neginf=-_INF_SURROGATE)


def _zero_reward_escape(model: TabularModel, V: np.ndarray, Q: np.ndarray, policy: np.ndarray) -> np.ndarray | None:
    """Second improvement test for undiscounted policy iteration, or None if it finds nothing.

    When greedy improvement stalls at gamma = 1, V solves the Bellman optimality equation, but that equation
    can have several solutions when zero-reward cycles exist: a group of states of value c < 0 may be able
    to keep itself going forever at reward 0 (value 0) using actions that only *tie* in Q. Find the largest
    set C of states with V < 0, each having a tied action with expected reward 0 whose continuation stays in
    C, and switch C to those actions; their value becomes 0, a strict improvement (nothing else decreases).
    """
    best = _row_max(Q)[:, None]
    candidate = (Q >= best - 1e-9 * np.maximum(1.0, np.abs(best))) & (model.R == 0.0)  # (S, A)
    in_set = (V < -_IMPROVE_TOL) & candidate.any(axis=1)
    if not in_set.any():
        return None
    S, A = model.n_states, model.n_actions
    entry_rows, entry_cols = model.entry_rows, model.P_csr.indices
    while True:
        # an action is usable if all its continuation mass stays inside the current set
        leaves = np.bincount(entry_rows, weights=~in_set[entry_cols], minlength=S * A).reshape(S, A) > 0
        usable = candidate & ~leaves
        new_set = in_set & usable.any(axis=1)
        if np.array_equal(new_set, in_set):
            break
        in_set = new_set
    if not in_set.any():
        return None
    return np.where(in_set, np.argmax(usable, axis=1), policy).astype(np.int64)


def _policy_iteration_rounds(
    model: TabularModel, policy: np.ndarray, gamma: float, max_rounds: int, known: tuple | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int] | None:
    """Policy iteration from ``policy``: (V, Q, policy, rounds), or None after ``max_rounds`` rounds.

    ``known = (policy, V)`` gives the value of the start policy when it is already known (gamma < 1 only).
    """
    for iteration in range(1, max_rounds + 1):
        if known is not None and iteration == 1:
            V = V_surrogate = known[1]
        else:
            V, V_surrogate = _evaluate(model, policy, gamma)
        Q = _backup(model, V_surrogate, gamma)
        improved = _improved_policy(Q, policy)
        if improved is not policy:
            policy = improved
            continue
        escaped = _zero_reward_escape(model, V_surrogate, Q, policy) if gamma == 1.0 else None
        if escaped is None:
            return V, Q, policy, iteration
        policy = escaped
    return None


def policy_iteration(env_or_model: ModelLike, gamma: float = 1.0, max_iterations: int = 10_000) -> DPResult:
    """Optimal values and policy by (exact) policy iteration.

    Starts from the greedy policy of one Bellman backup of V = 0 (``argmax_a R``), evaluates it exactly
    (as :func:`policy_evaluation`, a sparse solve) and improves greedily on ``Q = R + gamma P_cont V`` computed
    from a finite version of V, so that ``0 * inf`` never produces nan: infinite / nan values are replaced by
    +-1e12 (nan -> -1e12). The replacement is made at the never-terminating recurrent classes that cause the
    infinity, and states that merely *may* fall into one get the exact expectation of that (so a state that
    falls in with probability 0.01 scores about -1e10, not -1e12). A flat -1e12 for every infinite state can
    hide the way out when escaping requires passing through other currently-infinite states; the graded
    version does not.

    A state switches action only when the best action beats the current one by more than 1e-12 (relative to
    its magnitude when above 1), which guarantees termination; the new action is then the lowest index
    within 1e-12 of the best. Returns the final policy, its exact V (may contain +-inf at gamma = 1 when no
    policy can avoid an infinite outcome), Q from the finite V and the number of evaluate/improve rounds.

    At gamma = 1 the undiscounted Bellman equation can have several solutions when zero-reward cycles exist
    (a policy may stall at value c < 0 while the states could circle forever at value 0 using actions that
    only tie). When greedy improvement stalls, a second test looks for such a zero-reward closed set among
    the tied actions and switches to it (see ``_zero_reward_escape``) before declaring convergence.

    Each round is one sparse LU. From its start policy a large world can need many rounds (the N x N grid worlds
    of ``bench/bench_dp.py``: 22 at N = 100, 93 at N = 300, 27 s); :func:`value_iteration`, which ends in policy
    iteration from a well-informed policy, is the faster way to the same optimum there.
    """
    gamma = _check_gamma(gamma)
    if max_iterations < 1:
        raise ValueError(f"max_iterations must be >= 1, got {max_iterations}")
    model = tabular_model(env_or_model)
    found = _policy_iteration_rounds(model, greedy_policy(model.R), gamma, max_iterations)
    if found is None:
        raise RuntimeError(
            f"policy iteration did not converge within {max_iterations} iterations (gamma = {gamma}); try gamma < 1"
        )
    V, Q, policy, iterations = found
    return DPResult(V=V, Q=Q, policy=policy, iterations=iterations)
