"""Reading an env's model into a :class:`~sb3_mc.dp.model.TabularModel`: :func:`tabular_model`.

One way per kind of source, tried in this order: a ``TabularModel`` is taken as it is; an env id is made with
``gym.make`` and a DummyVecEnv gives its first env; then the unwrapped env's ``model_arrays()``, when it has one
and it does not return None (the contract is in the package's docstring), else its Gymnasium toy-text ``P``
(or the ``P`` mapping given itself), validated entry by entry.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import scipy.sparse as sp

from sb3_mc.dp.model import _PROB_TOL, TabularModel

_MODEL_HINT = (
    "dynamic programming needs a Gymnasium toy-text model "
    "`env.unwrapped.P[s][a] = [(prob, next_state, reward, terminated), ...]` or the arrays of "
    "`env.unwrapped.model_arrays()` (see sb3_mc.dp) "
    "(Blackjack-v1 has none: sb3_mc.blackjack_model.blackjack_tabular_model() is its model)"
)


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
    if P is None and hasattr(env_or_P, "num_envs"):
        raise ValueError(
            f"{type(env_or_P).__name__} does not give its envs' model here (a SubprocVecEnv's envs live in other "
            f"processes): pass the env id or one env made with gym.make; {_MODEL_HINT}"
        )
    if P is None:
        spec = getattr(env_or_P, "spec", None)
        name = getattr(spec, "id", None) or type(inner).__name__
        raise ValueError(
            f"environment {name!r} has no model (no `unwrapped.P`, no `unwrapped.model_arrays()`): {_MODEL_HINT}"
        )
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


def _model_arrays(env: Any) -> Any:
    """What the unwrapped env's ``model_arrays()`` gives, or None when it has no such method (or it gives None)."""
    if isinstance(env, Mapping) or (isinstance(env, Sequence) and not isinstance(env, (str, bytes))):
        return None  # a P mapping itself
    method = getattr(getattr(env, "unwrapped", env), "model_arrays", None)
    return method() if callable(method) else None


def _model_from_arrays(arrays: Any) -> TabularModel:
    """Validate ``(next_states, probs, rewards)`` (``model_arrays()``'s contract) and make a :class:`TabularModel`."""
    try:
        next_states, probs, rewards = arrays
    except (TypeError, ValueError):
        raise ValueError(
            f"model_arrays() must give (next_states, probs, rewards) or None, got {type(arrays).__name__}"
        ) from None
    rewards = np.asarray(rewards, dtype=np.float64)
    probs = np.asarray(probs, dtype=np.float64)
    if rewards.ndim != 2 or probs.ndim != 3 or probs.shape[:2] != rewards.shape:
        raise ValueError(
            f"model_arrays(): probs must have shape (S, A, K) and rewards (S, A), got {probs.shape} and {rewards.shape}"
        )
    S, A, K = probs.shape
    nxt = np.asarray(next_states)
    if nxt.dtype.kind not in "iu":
        raise ValueError(f"model_arrays(): next_states must be integers, got {nxt.dtype}")
    try:
        nxt = np.broadcast_to(nxt, probs.shape)
    except ValueError:
        raise ValueError(f"model_arrays(): next_states of shape {nxt.shape} do not fit probs {probs.shape}") from None
    if not np.isfinite(rewards).all():
        raise ValueError("model_arrays(): rewards must be finite")
    if not (np.isfinite(probs).all() and probs.min(initial=0.0) >= 0.0):
        raise ValueError("model_arrays(): probs must be finite and >= 0")
    mass = np.zeros((S, A))
    for k in range(K):
        mass += probs[..., k]
    if mass.max(initial=0.0) > 1.0 + _PROB_TOL:
        raise ValueError("model_arrays(): the probabilities of a state-action pair sum to more than 1")
    keep = probs.reshape(S * A, K) > 0.0
    columns = nxt.reshape(S * A, K)[keep]
    if columns.size and (columns.min() < 0 or columns.max() >= S):
        raise ValueError(f"model_arrays(): a next state of positive probability is outside 0..{S - 1}")
    indptr = np.concatenate([[0], np.cumsum(keep.sum(axis=1))])
    matrix = sp.csr_array((probs.reshape(S * A, K)[keep], columns, indptr), shape=(S * A, S))
    return TabularModel(matrix, rewards)  # adds up repeated next states


def tabular_model(env_or_P: Any) -> TabularModel:
    """Build a validated sparse :class:`TabularModel` from an env, its id or its ``P`` mapping.

    Accepts a Gymnasium env (wrappers such as TimeLimit are fine: the unwrapped env is read), its id (made with
    ``gym.make``), a VecEnv that has the model itself (a native one, such as ``envs.GridWorldVecEnv``) or a
    DummyVecEnv (its first env; all of a DummyVecEnv's envs share one model), the ``P`` mapping itself (dict of
    dicts or list of lists of ``(prob, next_state, reward, terminated)`` tuples), or an existing
    ``TabularModel`` (returned as is). The env's model is read through ``unwrapped.model_arrays()`` when it has
    that method and it gives arrays (no Python-object ``P`` is built: the grid worlds of ``envs`` do so), else
    through ``unwrapped.P``.

    Raises:
        ValueError: the env has no model, or the model is malformed (missing actions, negative probabilities,
            probabilities not summing to 1 within 1e-6, next states out of range); for ``P`` the message names
            the offending state and action.
    """
    if isinstance(env_or_P, TabularModel):
        return env_or_P
    env_or_P = _env_of(env_or_P)
    arrays = _model_arrays(env_or_P)
    if arrays is not None:
        return _model_from_arrays(arrays)
    return _model_from_P(_extract_P(env_or_P))
