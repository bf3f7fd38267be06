"""What dynamic programming says of an env and of a policy in it: the one exact evaluator of `train`, `show` and
`compare`.

`ExactEvaluator(env, gamma)` finds the env's model (its toy-text `P`, or for Blackjack-v1, which has none,
`sb3_mc.blackjack_model`'s), its optimum, its start distribution and the states a policy acts in; then it
scores any deterministic policy: its exact value from the env's own start, the share of those states where it
acts optimally, and the lines `train` and `show` print about it.
"""

from __future__ import annotations

import sys
from functools import cached_property
from typing import Any

import gymnasium as gym
import numpy as np

from sb3_mc.cli.shared import error_text
from sb3_mc.common.start_states import agent_states, is_blackjack, start_distribution

__all__ = ["PI_MAX_STATES", "ExactEvaluator", "dp_model", "optimum", "solve"]

# Above this many states policy iteration needs many sparse solves (27 s at 300x300); value iteration is faster.
PI_MAX_STATES = 20_000


def dp_model(env: gym.Env) -> Any:
    """What dynamic programming solves for `env`: its toy-text model, or for Blackjack-v1 (which has none of its
    own) sb3_mc.blackjack_model's exact one. ValueError (saying why) for an env without a model."""
    from sb3_mc.dp import tabular_model

    if is_blackjack(env):
        from sb3_mc.blackjack_model import blackjack_tabular_model

        return blackjack_tabular_model()
    return tabular_model(env)


def solve(model: Any, gamma: float) -> Any:
    """The exact optimum of a model: policy iteration (exact evaluation inside, so Q* holds to machine precision and
    a tie tolerance of 1e-9 means what it says), value iteration to 1e-12 for large models or where policy
    iteration fails. RuntimeError when the optimum is unbounded or undefined (gamma 1, no terminal reachable)."""
    from sb3_mc.dp import policy_iteration, value_iteration

    if model.n_states <= PI_MAX_STATES:
        try:
            solution = policy_iteration(model, gamma=gamma)
        except RuntimeError:
            solution = None
        if solution is not None and np.all(np.isfinite(solution.V)):  # else value iteration says what is wrong
            return solution
    return value_iteration(model, gamma=gamma, tol=1e-12)


class ExactEvaluator:
    """The exact optimum of an env and the exact scores of policies in it (NaN scores for an env without a model).

    :param env: the plain env (no exploring starts: its start is where values are taken from)
    :param gamma: the discount
    :param solution: an optimum already solved for this env and gamma (else solved when first needed)
    """

    def __init__(self, env: gym.Env, gamma: float, solution: Any = None) -> None:
        self.gamma = float(gamma)
        self.blackjack_rules = None
        if is_blackjack(env):
            from sb3_mc import blackjack_model as bm

            self.blackjack_rules = bm.rules_of(env)
        self.why_no_model: str | None = None  # what dynamic programming found missing, for an env without a model
        try:
            self.model = dp_model(env)
        except ValueError as error:
            self.model, self.why_no_model = None, str(error)
        self._solution = solution
        self.start: np.ndarray | None = None
        self.states = np.zeros(0, dtype=np.int64)
        if self.model is None:
            return
        if self.blackjack_rules is not None:
            from sb3_mc import blackjack_model as bm

            self.start = bm.initial_distribution()
        else:
            self.start = start_distribution(env, self.model.n_states)
        self.states = agent_states(env, start=None if self.blackjack_rules else self.start)

    @property
    def has_model(self) -> bool:
        return self.model is not None

    @property
    def solution(self) -> Any:
        """The exact optimum (Q, V, policy); RuntimeError when it is unbounded or undefined, None without a model."""
        if self._solution is None and self.model is not None:
            self._solution = solve(self.model, self.gamma)
        return self._solution

    @property
    def optimal_policy(self) -> np.ndarray:
        """The DP optimum's policy (not argmax Q*: at gamma = 1 a zero-cost loop can tie with it)."""
        return self.solution.policy

    @cached_property
    def optimal_value(self) -> float:
        """The optimum's exact value from the env's own start."""
        return self.policy_value(self.optimal_policy)

    def values(self, policy: np.ndarray) -> np.ndarray:
        """The exact V of a policy (a table of actions, or of action probabilities per state)."""
        from sb3_mc.dp import policy_evaluation

        return policy_evaluation(self.model, policy, gamma=self.gamma)

    def policy_value(self, policy: np.ndarray) -> float:
        """The exact value of a deterministic policy (0-based actions) from the env's own start distribution."""
        if self.blackjack_rules is not None:
            from sb3_mc import blackjack_model as bm

            return bm.policy_start_value(policy, self.blackjack_rules, self.gamma)
        assert self.start is not None, "an env without a model has no exact value"
        support = self.start > 0
        return float(np.dot(self.start[support], self.values(policy)[support]))

    def optimal_action_share(self, policy: np.ndarray, states: np.ndarray | None = None) -> float:
        """The share of `states` (default: where a policy acts) whose action is optimal (ties within 1e-9 count)."""
        from sb3_mc.dp import optimal_actions

        states = self.states if states is None else np.asarray(states, dtype=np.int64)
        if not states.size:
            return float("nan")
        policy = np.asarray(policy, dtype=np.int64)
        optimal = optimal_actions(self.solution.Q[states])[np.arange(states.size), policy[states]]
        return float(optimal.mean())

    def metrics(self, policy: np.ndarray) -> tuple[float, float, float]:
        """(policy value, optimal value, optimal-action share) of a deterministic policy; NaNs without a model."""
        if self.model is None:
            return float("nan"), float("nan"), float("nan")
        return self.policy_value(policy), float(self.optimal_value), self.optimal_action_share(policy)

    # ---------------------------------------------------------------------------------- printed notes
    def start_value_note(self, policy: np.ndarray) -> str:
        """The policy's exact value from the env's own start (not an exploring one), beside the optimum's."""
        return (
            f"value of this policy from the env's start: {self.policy_value(policy):.4f} (optimal: "
            f"{self.optimal_value:.4f}, dynamic programming)"
        )

    def blackjack_notes(self, policy: np.ndarray) -> list[str]:
        """Blackjack: the policy's exact value on the env's own deal and rules, and its agreement with Figure 5.2."""
        from sb3_mc import blackjack_model as bm

        rules = self.blackjack_rules
        if rules is None:
            return []
        return [
            f"value of this policy on the env's own deal (sab={rules.sab}, natural={rules.natural}): "
            f"{self.policy_value(policy):.4f} a hand (optimal: {self.optimal_value:.4f}, exact)",
            f"agrees with Sutton & Barto's Figure 5.2 in {bm.figure_5_2_agreement(policy):.1%} of its 200 cells",
        ]


def optimum(env: gym.Env, gamma: float) -> Any:
    """The env's exact optimum (Q, V, policy), or None for an env without a model, or one DP cannot solve (said on
    stderr: the printout then has no optimum beside the learned values, and the user should know why)."""
    try:
        return ExactEvaluator(env, gamma).solution
    except ValueError:
        return None
    except RuntimeError as error:
        print(
            f"note: no exact optimum to compare with: {error_text(error)} (at gamma=1 a state from which no terminal "
            "can be reached makes the optimal values unbounded or undefined; --gamma below 1 always has one)",
            file=sys.stderr,
        )
        return None
