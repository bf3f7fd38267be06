"""Dynamic-programming ground truth for tabular environments.

The Monte Carlo methods in this package are judged against exact values. For environments that expose a
Gymnasium toy-text model, ``env.unwrapped.P[s][a] = [(prob, next_state, reward, terminated), ...]``
(FrozenLake-v1, CliffWalking-v1, Taxi-v4, our grid world), this module turns the model into dense numpy
arrays once and then computes optimal values and policies (value / policy iteration) and the exact value of
a given deterministic policy, including undiscounted improper policies whose values may be infinite.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = [
    "DPResult",
    "TabularModel",
    "greedy_policy",
    "policy_evaluation",
    "policy_iteration",
    "tabular_model",
    "value_iteration",
]

_PROB_TOL = 1e-6  # tolerance on sum_s' P(s' | s, a) == 1 when validating a model
_LEAK_TOL = 1e-12  # a state "leaks" (can terminate) when its continuation mass is below 1 - _LEAK_TOL
_IMPROVE_TOL = 1e-12  # policy iteration switches an action only for a gain larger than this
_INF_SURROGATE = 1e12  # finite stand-in for +-inf / nan values when computing Q in policy iteration

_MODEL_HINT = (
    "dynamic programming needs a Gymnasium toy-text model "
    "`env.unwrapped.P[s][a] = [(prob, next_state, reward, terminated), ...]` "
    "(e.g. Blackjack-v1 has none)"
)


@dataclass(frozen=True, eq=False)
class TabularModel:
    """Dense, read-only array form of a toy-text model, so every DP sweep is a single matrix product.

    ``P_cont[s, a, s']`` is the probability of moving from ``s`` to ``s'`` under ``a`` *and continuing*:
    transitions flagged ``terminated=True`` are left out because the value after termination is 0, so the
    row sums of ``P_cont`` are the probability of not terminating. ``R[s, a]`` is the expected immediate
    reward (terminating transitions included).
    """

    P_cont: np.ndarray
    R: np.ndarray

    def __post_init__(self) -> None:
        p_cont = np.array(self.P_cont, dtype=np.float64)
        reward = np.array(self.R, dtype=np.float64)
        if p_cont.ndim != 3 or p_cont.shape[0] != p_cont.shape[2]:
            raise ValueError(f"P_cont must have shape (S, A, S), got {p_cont.shape}")
        if reward.shape != p_cont.shape[:2]:
            raise ValueError(f"R must have shape {p_cont.shape[:2]} to match P_cont, got {reward.shape}")
        p_cont.setflags(write=False)
        reward.setflags(write=False)
        object.__setattr__(self, "P_cont", p_cont)
        object.__setattr__(self, "R", reward)

    @property
    def n_states(self) -> int:
        """Number of states S."""
        return int(self.P_cont.shape[0])

    @property
    def n_actions(self) -> int:
        """Number of actions A."""
        return int(self.P_cont.shape[1])


@dataclass(frozen=True, eq=False)
class DPResult:
    """Output of value / policy iteration: values, action values, a greedy policy and the sweep count."""

    V: np.ndarray  # (S,)
    Q: np.ndarray  # (S, A)
    policy: np.ndarray  # (S,) int64
    iterations: int


# What the DP functions accept: a TabularModel, a toy-text P mapping, or a Gymnasium env exposing one.
ModelLike = Any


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


def _extract_P(env_or_P: Any) -> Any:
    """Return the toy-text P mapping of an env (through any wrappers), or the argument if it is a P."""
    if isinstance(env_or_P, Mapping) or (isinstance(env_or_P, Sequence) and not isinstance(env_or_P, (str, bytes))):
        return env_or_P
    inner = getattr(env_or_P, "unwrapped", env_or_P)
    P = getattr(inner, "P", None)
    if P is None:
        spec = getattr(env_or_P, "spec", None)
        name = getattr(spec, "id", None) or type(inner).__name__
        raise ValueError(f"environment {name!r} has no model (no `unwrapped.P`): {_MODEL_HINT}")
    return P


def tabular_model(env_or_P: Any) -> TabularModel:
    """Build a validated dense :class:`TabularModel` from a toy-text env or its ``P`` mapping.

    Accepts a Gymnasium env (``env.unwrapped.P`` is used, so wrappers such as TimeLimit are fine), the ``P``
    mapping itself (dict of dicts or list of lists of ``(prob, next_state, reward, terminated)`` tuples), or
    an existing ``TabularModel`` (returned as is). This is the only place that loops over ``P`` in Python.

    Raises:
        ValueError: the env has no model, or ``P`` is malformed (missing actions, negative probabilities,
            probabilities not summing to 1 within 1e-6, next states out of range); the message names the
            offending state and action.
    """
    if isinstance(env_or_P, TabularModel):
        return env_or_P
    P = _extract_P(env_or_P)
    state_keys = _index_set(P, "P")
    n_states = len(state_keys)
    if n_states == 0:
        raise ValueError("P has no states")
    _check_indices(state_keys, n_states, "P (states)")
    first = P[min(state_keys, key=operator.index)]
    n_actions = len(_index_set(first, "P[0]"))
    if n_actions == 0:
        raise ValueError("state 0 has no actions")

    p_cont = np.zeros((n_states, n_actions, n_states), dtype=np.float64)
    reward = np.zeros((n_states, n_actions), dtype=np.float64)
    for s_key in state_keys:
        s = operator.index(s_key)
        actions = P[s_key]
        action_keys = _index_set(actions, f"P[{s}]")
        if len(action_keys) != n_actions:
            raise ValueError(f"state {s} has {len(action_keys)} actions, expected {n_actions} (as state 0)")
        _check_indices(action_keys, n_actions, f"P[{s}] (actions)")
        for a_key in action_keys:
            a = operator.index(a_key)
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
                reward[s, a] += prob * rew
                if not terminated:
                    p_cont[s, a, next_state] += prob
            if abs(total - 1.0) > _PROB_TOL:
                raise ValueError(f"probabilities of P[{s}][{a}] sum to {total:.6g}, not 1 (state {s}, action {a})")
    return TabularModel(P_cont=p_cont, R=reward)


def _check_gamma(gamma: float) -> float:
    gamma = float(gamma)
    if not 0.0 < gamma <= 1.0:  # also rejects nan
        raise ValueError(f"gamma must be in (0, 1], got {gamma}")
    return gamma


def _backup(model: TabularModel, V: np.ndarray, gamma: float) -> np.ndarray:
    """Q = R + gamma * P_cont @ V, as one (S*A, S) @ (S,) product."""
    S, A = model.n_states, model.n_actions
    return model.R + gamma * (model.P_cont.reshape(S * A, S) @ V).reshape(S, A)


def greedy_policy(Q: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    """Greedy policy of ``Q`` with reproducible tie-breaking.

    For each state, picks the lowest action index whose value is within ``tol`` of the row maximum, so
    floating-point noise between (near-)tied actions never changes the result. ``nan`` entries are treated
    as ``-inf``. Returns an int64 array of shape (S,).
    """
    Q = np.asarray(Q, dtype=np.float64)
    if Q.ndim != 2 or Q.shape[1] == 0:
        raise ValueError(f"Q must have shape (S, A) with A >= 1, got {Q.shape}")
    Q = np.where(np.isnan(Q), -np.inf, Q)
    best = Q.max(axis=1, keepdims=True)
    near_best = Q >= best - tol
    return np.argmax(near_best, axis=1).astype(np.int64)


def value_iteration(
    env_or_model: ModelLike, gamma: float = 1.0, tol: float = 1e-10, max_iterations: int = 100_000
) -> DPResult:
    """Optimal values by value iteration, starting from V = 0.

    Each sweep is ``Q = R + gamma * P_cont @ V; V = max_a Q``; it stops once ``max |V_new - V| < tol``.
    ``Q`` is recomputed from the final ``V`` and the policy is ``greedy_policy(Q)``. At ``gamma == 1``
    this converges when terminating is always possible and never worth avoiding (e.g. FrozenLake,
    CliffWalking); otherwise a RuntimeError is raised after ``max_iterations`` sweeps. Caveat at
    ``gamma == 1`` with rewards of both signs: a zero-reward self-sustaining cycle can make VI settle on a
    Bellman fixed point that no policy achieves; :func:`policy_iteration` (exact evaluation) is safer there.
    """
    gamma = _check_gamma(gamma)
    if not tol > 0:
        raise ValueError(f"tol must be > 0, got {tol}")
    if max_iterations < 1:
        raise ValueError(f"max_iterations must be >= 1, got {max_iterations}")
    model = tabular_model(env_or_model)
    V = np.zeros(model.n_states)
    iterations = 0
    delta = math.inf
    while not delta < tol:  # also keeps going (until max_iterations) on nan
        if iterations == max_iterations:
            raise RuntimeError(
                f"value iteration did not converge within {max_iterations} iterations "
                f"(last max |V_new - V| = {delta:.3g}, gamma = {gamma}); "
                "values may be unbounded at gamma = 1, try gamma < 1"
            )
        V_new = _backup(model, V, gamma).max(axis=1)
        delta = float(np.max(np.abs(V_new - V)))
        V = V_new
        iterations += 1
    Q = _backup(model, V, gamma)
    return DPResult(V=V, Q=Q, policy=greedy_policy(Q), iterations=iterations)


def _reaches(adj: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Mask of states with a path (of length >= 0) in the graph ``adj`` to some state of ``target``."""
    reached = target.copy()
    frontier = target.copy()
    while frontier.any():
        new = adj[:, frontier].any(axis=1) & ~reached
        reached |= new
        frontier = new
    return reached


def _closure(adj: np.ndarray) -> np.ndarray:
    """Reflexive-transitive closure of a boolean adjacency matrix (repeated squaring)."""
    reach = adj | np.eye(adj.shape[0], dtype=bool)
    while True:
        as_float = reach.astype(np.float64)
        new = (as_float @ as_float) > 0
        if np.array_equal(new, reach):
            return reach
        reach = new


def _recurrent_class_values(P_zz: np.ndarray, r_z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Recurrent states of a closed, non-terminating chain and their undiscounted total reward.

    Returns ``(recurrent_mask, values)``; values are 0 for classes with only zero rewards, ``+inf`` /
    ``-inf`` when the class has nonzero rewards and a positive / negative mean reward under its stationary
    distribution (the total grows linearly), and ``nan`` when rewards are nonzero but average to zero (the
    partial sums oscillate instead of converging).
    """
    reach = _closure(P_zz > 0)
    recurrent = ~(reach & ~reach.T).any(axis=1)  # i recurrent iff everything i reaches reaches i back
    values = np.zeros(len(r_z))
    assigned = ~recurrent
    for i in np.flatnonzero(recurrent):
        if assigned[i]:
            continue
        members = reach[i]  # for a recurrent state, what it reaches is exactly its class
        assigned |= members
        r = r_z[members]
        if not r.any():
            value = 0.0
        elif (r >= 0).all():
            value = math.inf
        elif (r <= 0).all():
            value = -math.inf
        else:
            sub = P_zz[np.ix_(members, members)]
            k = len(r)
            system = np.vstack([sub.T - np.eye(k), np.ones((1, k))])
            rhs = np.zeros(k + 1)
            rhs[-1] = 1.0
            stationary = np.linalg.lstsq(system, rhs, rcond=None)[0]
            mean = float(stationary @ r)
            scale = float(np.abs(r).max())
            value = math.nan if abs(mean) <= 1e-9 * scale else math.copysign(math.inf, mean)
        values[members] = value
    return recurrent, values


def _undiscounted_policy_values(P_pi: np.ndarray, R_pi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact expected total reward of a Markov reward process with sub-stochastic transitions P_pi.

    Returns ``(V, V_surrogate)``. ``V`` is exact (may hold +-inf / nan, see :func:`policy_evaluation`).
    ``V_surrogate`` equals ``V`` where it is finite; elsewhere it is the value obtained when entering an
    infinite (or nan) recurrent class pays a one-off +-1e12 (nan -> -1e12) instead, which is finite and
    still graded by the probability of ending up there (used by policy iteration).
    """
    S = len(R_pi)
    adj = P_pi > 0
    leak = P_pi.sum(axis=1) < 1.0 - _LEAK_TOL
    closed = ~_reaches(adj, leak)  # Z: can never terminate
    V = np.zeros(S)
    recurrent = np.zeros(S, dtype=bool)
    if closed.any():
        z_idx = np.flatnonzero(closed)
        rec_z, values_z = _recurrent_class_values(P_pi[np.ix_(z_idx, z_idx)], R_pi[z_idx])
        recurrent[z_idx[rec_z]] = True
        V[z_idx[rec_z]] = values_z[rec_z]
    reach_neg = _reaches(adj, recurrent & (V == -np.inf))
    reach_pos = _reaches(adj, recurrent & (V == np.inf))
    reach_nan = _reaches(adj, recurrent & np.isnan(V))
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
            known = np.flatnonzero(~block)
            system = np.eye(len(idx)) - P_pi[np.ix_(idx, idx)]
            rhs = R_pi[idx] + P_pi[np.ix_(idx, known)] @ V_sur[known]
            V_sur[idx] = np.linalg.solve(system, rhs)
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


def _evaluate(model: TabularModel, policy: np.ndarray, gamma: float) -> tuple[np.ndarray, np.ndarray]:
    """(exact V, finite surrogate of V) of a validated deterministic policy."""
    states = np.arange(model.n_states)
    P_pi = model.P_cont[states, policy]
    R_pi = model.R[states, policy]
    if gamma < 1.0:
        V = np.linalg.solve(np.eye(model.n_states) - gamma * P_pi, R_pi)
        return V, V
    return _undiscounted_policy_values(P_pi, R_pi)


def policy_evaluation(env_or_model: ModelLike, policy: np.ndarray, gamma: float = 1.0) -> np.ndarray:
    """Exact value V (S,) of a deterministic policy (array of S action indices).

    ``gamma < 1``: solves ``(I - gamma P_pi) V = R_pi`` with ``np.linalg.solve``.

    ``gamma == 1``: the policy may be improper (never terminate from some states, e.g. "always LEFT"
    bumping into a wall forever), so the value is the expected total reward computed exactly from the
    structure of the support graph of ``P_pi``:

    1. "Leak" states have continuation mass ``< 1 - 1e-12`` (they can terminate). ``Z`` = states that cannot
       reach any leak state: a closed set that never terminates. States outside ``Z`` can terminate.
    2. Inside ``Z``, the recurrent classes (closed communicating classes) are found. A class whose rewards
       are all 0 has value 0. Otherwise its rewards accumulate forever: ``-inf`` if they are all <= 0,
       ``+inf`` if all >= 0; with mixed signs the sign of the stationary mean reward decides, and ``nan`` is
       returned when that mean is 0 (the partial sums oscillate, no limit).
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
        ValueError: bad gamma, policy shape != (S,), non-integer or out-of-range actions.
    """
    gamma = _check_gamma(gamma)
    model = tabular_model(env_or_model)
    return _evaluate(model, _check_policy(model, policy), gamma)[0]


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
    best = Q.max(axis=1, keepdims=True)
    candidate = (Q >= best - 1e-9 * np.maximum(1.0, np.abs(best))) & (model.R == 0.0)  # (S, A)
    in_set = (V < -_IMPROVE_TOL) & candidate.any(axis=1)
    outside_support = model.P_cont > 0  # (S, A, S)
    while True:
        # an action is usable if all its continuation mass stays inside the current set
        usable = candidate & ~(outside_support & ~in_set[None, None, :]).any(axis=2)
        new_set = in_set & usable.any(axis=1)
        if np.array_equal(new_set, in_set):
            break
        in_set = new_set
    if not in_set.any():
        return None
    return np.where(in_set, np.argmax(usable, axis=1), policy).astype(np.int64)


def policy_iteration(env_or_model: ModelLike, gamma: float = 1.0, max_iterations: int = 10_000) -> DPResult:
    """Optimal values and policy by (exact) policy iteration.

    Starts from the greedy policy of one Bellman backup of V = 0 (``argmax_a R``), evaluates it exactly
    (as :func:`policy_evaluation`) and improves greedily on ``Q = R + gamma P_cont V`` computed from a finite
    version of V, so that ``0 * inf`` never produces nan: infinite / nan values are replaced by +-1e12
    (nan -> -1e12). The replacement is made at the never-terminating recurrent classes that cause the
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
    """
    gamma = _check_gamma(gamma)
    if max_iterations < 1:
        raise ValueError(f"max_iterations must be >= 1, got {max_iterations}")
    model = tabular_model(env_or_model)
    states = np.arange(model.n_states)
    policy = greedy_policy(model.R)
    for iteration in range(1, max_iterations + 1):
        V, V_surrogate = _evaluate(model, policy, gamma)
        Q = _backup(model, V_surrogate, gamma)
        current = Q[states, policy]
        threshold = _IMPROVE_TOL * np.maximum(1.0, np.abs(current))
        improve = Q.max(axis=1) > current + threshold
        if improve.any():
            policy = np.where(improve, greedy_policy(Q, tol=_IMPROVE_TOL), policy).astype(np.int64)
            continue
        escaped = _zero_reward_escape(model, V_surrogate, Q, policy) if gamma == 1.0 else None
        if escaped is None:
            return DPResult(V=V, Q=Q, policy=policy, iterations=iteration)
        policy = escaped
    raise RuntimeError(
        f"policy iteration did not converge within {max_iterations} iterations (gamma = {gamma}); try gamma < 1"
    )
