"""Exact evaluation of a policy: :func:`policy_evaluation`, a sparse solve, also of undiscounted improper policies.

At gamma = 1 a policy may never end from some states; their values (finite, +-inf or nan) are read off the
recurrent classes of the policy's chain before the remaining, transient states are solved exactly.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import breadth_first_order, connected_components
from scipy.sparse.linalg import splu, spsolve

from sb3_mc.dp.model import _PROB_TOL, ModelLike, TabularModel, _check_gamma
from sb3_mc.dp.reading import tabular_model

_LEAK_TOL = 1e-12  # a state "leaks" (can terminate) when its continuation mass is below 1 - _LEAK_TOL
_INF_SURROGATE = 1e12  # finite stand-in for +-inf / nan values when computing Q in policy iteration
_DENSE_STATIONARY = 2000  # recurrent classes up to this size get their stationary law by dense least squares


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


def _finite_surrogate(V: np.ndarray) -> np.ndarray:
    """Replace +-inf by +-1e12 and nan by -1e12 so that 0 * inf cannot create nan in a backup."""
    return np.nan_to_num(V, nan=-_INF_SURROGATE, posinf=_INF_SURROGATE, neginf=-_INF_SURROGATE)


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
