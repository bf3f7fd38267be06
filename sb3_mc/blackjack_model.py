"""Blackjack-v1's exact model for the agents: its re-exported names, its sparse form and the exact values of policies.

The model itself (the MDP on Blackjack-v1's observations, the deal, the dealer's play, the rules' payoffs,
Figure 5.2's policy) lives in :mod:`envs.blackjack_model`, which needs no agent code; its names are all
available here too. What is added needs the rest of this package: the model as a
:class:`sb3_mc.dp.TabularModel`, the exact value of a policy from the deal (:func:`policy_start_value`) and
the rules of a given env or VecEnv (:func:`rules_of`).
"""

from __future__ import annotations

from functools import cache
from typing import Any

import numpy as np
from gymnasium import spaces

from envs.blackjack_model import (
    CARD_PROBS,
    CARD_VALUES,
    DEALER_SCORES,
    FIGURE_5_2_POLICY,
    HIT,
    N_STATES,
    OBSERVATION_SPACE,
    STICK,
    Model,
    Rules,
    Transition,
    blackjack_model,
    dealer_distribution,
    figure_5_2_agreement,
    figure_5_2_cells,
    initial_distribution,
    natural_stick_value,
    observation_of,
    reachable_states,
    start_value,
    state_index,
    state_indices,
    threshold_policy,
)
from sb3_mc import dp
from sb3_mc.common.vec_attrs import first_env_attr

__all__ = [
    "CARD_PROBS",
    "CARD_VALUES",
    "DEALER_SCORES",
    "FIGURE_5_2_POLICY",
    "HIT",
    "N_STATES",
    "OBSERVATION_SPACE",
    "STICK",
    "Model",
    "Rules",
    "Transition",
    "blackjack_model",
    "blackjack_tabular_model",
    "dealer_distribution",
    "figure_5_2_agreement",
    "figure_5_2_cells",
    "initial_distribution",
    "natural_stick_value",
    "observation_of",
    "policy_start_value",
    "reachable_states",
    "rules_of",
    "start_value",
    "state_index",
    "state_indices",
    "threshold_policy",
]

_NO_SETTING = object()


@cache
def blackjack_tabular_model() -> dp.TabularModel:
    """The model as a (sparse) read-only :class:`sb3_mc.dp.TabularModel` (cached: DP on it needs no rebuild)."""
    return dp.tabular_model(blackjack_model())


def policy_start_value(policy: np.ndarray, rules: Rules | None = None, gamma: float = 1.0) -> float:
    """The exact expected (discounted) return of a deterministic policy (704 actions) from Gymnasium's deal."""
    policy = np.asarray(policy)
    values = dp.policy_evaluation(blackjack_tabular_model(), policy.astype(np.int64), gamma=gamma)
    return start_value(values, policy, rules)


def rules_of(env: Any) -> Rules:
    """The `sab` and `natural` settings of a Blackjack env (through any wrappers) or of a VecEnv of them.

    ValueError when `env` does not play Blackjack (other spaces, or no such settings).
    """
    if env.observation_space != OBSERVATION_SPACE or env.action_space != spaces.Discrete(2):
        raise ValueError(
            f"not a Blackjack env: expected observations {OBSERVATION_SPACE} and actions Discrete(2), got "
            f"{env.observation_space} and {env.action_space}"
        )
    settings = []
    for setting in ("sab", "natural"):
        if hasattr(env, "get_attr"):
            value = first_env_attr(env, setting, _NO_SETTING)
        else:
            value = getattr(env.unwrapped, setting, _NO_SETTING)
        if value is _NO_SETTING:
            raise ValueError(f"{env!r} has the spaces of Blackjack but no {setting!r} setting")
        settings.append(bool(value))
    return Rules(*settings)
