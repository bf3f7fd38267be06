"""Dynamic-programming ground truth for tabular environments.

The Monte Carlo methods of this package are judged against exact values. This package turns an env's model
into sparse arrays once (:func:`tabular_model`: one row of continuation probabilities per state-action pair,
scipy CSR) and then computes optimal values and policies (:func:`value_iteration`, :func:`policy_iteration`)
and the exact value of a given policy (:func:`policy_evaluation`), including undiscounted improper policies
whose values may be infinite. Nothing of size S x S is ever allocated, so worlds of about a million
state-action pairs are solved in seconds.

How an env gives its model, read from ``env.unwrapped`` (any wrappers are looked through), one of:

- ``model_arrays()``, a method returning ``(next_states, probs, rewards)`` as numpy arrays, or None to say
  "read my ``P``" (e.g. when ``P`` was set by hand). With S states, A actions and K outcomes per pair:
  ``next_states`` holds integers, shape (S, A, K) or broadcasting to it; ``probs`` (S, A, K) floats: from ``s``
  under ``a`` the episode moves to ``next_states[s, a, k]`` and goes on with probability ``probs[s, a, k]``,
  and the rest of the mass, ``1 - probs[s, a].sum()``, ends it (the value after the end is 0); a probability 0
  is no outcome, and outcomes with the same next state add up; ``rewards`` (S, A) floats,
  the expected immediate reward, terminating transitions included. The grid worlds of ``envs`` provide it
  (``envs.GridWorldEnv.model_arrays``), so a grid of a million cells is read without building the Python
  objects of its ``P``.
- ``P``, Gymnasium's toy-text model ``P[s][a] = [(prob, next_state, reward, terminated), ...]``
  (FrozenLake-v1, CliffWalking-v1, Taxi-v4), checked entry by entry.

The modules, one job each: :mod:`~sb3_mc.dp.model` (:class:`TabularModel`, :class:`DPResult`, one backup),
:mod:`~sb3_mc.dp.reading` (:func:`tabular_model`), :mod:`~sb3_mc.dp.greedy_actions` (:func:`optimal_actions`,
:func:`greedy_policy`), :mod:`~sb3_mc.dp.evaluation` (:func:`policy_evaluation`),
:mod:`~sb3_mc.dp.improvement` (:func:`policy_iteration`) and :mod:`~sb3_mc.dp.sweeps` (:func:`value_iteration`).
"""

from sb3_mc.dp.evaluation import policy_evaluation
from sb3_mc.dp.greedy_actions import TIE_TOL, greedy_policy, greedy_policy_that_ends, optimal_actions
from sb3_mc.dp.improvement import policy_iteration
from sb3_mc.dp.model import DPResult, ModelLike, TabularModel
from sb3_mc.dp.reading import tabular_model
from sb3_mc.dp.sweeps import value_iteration

__all__ = [
    "DPResult",
    "ModelLike",
    "TabularModel",
    "TIE_TOL",
    "greedy_policy",
    "greedy_policy_that_ends",
    "optimal_actions",
    "policy_evaluation",
    "policy_iteration",
    "tabular_model",
    "value_iteration",
]
