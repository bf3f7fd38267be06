"""What `train` and `show` print and draw of a model: its policy and values beside the exact ones, and notes on
how far from them it is (the exact part is `sb3_mc.cli.exact`'s)."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from sb3_mc.cli.exact import ExactEvaluator
from sb3_mc.cli.models import learned_policy_and_values
from sb3_mc.cli.unvisited_states import decision_states, unvisited_line
from sb3_mc.common.start_states import is_blackjack

__all__ = ["EXACT_TARGET_TITLE", "TEXT_WIDTH", "describe", "save_png"]

EXACT_TARGET_TITLE = "evaluated policy, exact (dynamic programming)"
TEXT_WIDTH = 200  # the widest picture `show` and `train` print; a larger grid's is left to --png


def describe(model: Any, env: gym.Env, solution: Any) -> str:
    """The model's policy and values as text, beside the dynamic-programming `solution` where there is one.

    States training never visited are marked (`?` actions, `.` or `-` values), and a line counts them.
    """
    from sb3_mc import text

    layout = text.grid_layout(env)
    states = decision_states(env, model.n_states)
    if layout is not None:
        body, notes = _describe_grid(model, env, layout, solution)
    else:
        body, notes = _describe_table(model, env, states, solution)
    unvisited = unvisited_line(model, states, grid=layout is not None)
    if unvisited:
        notes.append(unvisited)
    return f"{body}\n\n" + "\n".join(notes) if notes else body


def _describe_grid(model: Any, env: gym.Env, layout: Any, solution: Any) -> tuple[str, list[str]]:
    """Policy arrows and utilities of a grid world, learned beside optimal; how many actions are optimal (ties
    count: DP's picture shows one of them) and the policy's exact value from the start."""
    from sb3_mc import text
    from sb3_mc.dp import optimal_actions

    gamma = float(model.gamma)
    policy, values = learned_policy_and_values(model)
    lines = []
    if policy is not None:
        right = text.policy_picture(layout, solution.policy) if solution is not None else ""
        picture = text.side_by_side(
            text.policy_picture(layout, policy, ~model.visited),
            right,
            titles=("learned policy", "optimal policy (dynamic programming)" if right else ""),
        )
        lines.extend([_fitting(picture, "the policy"), ""])
    if policy is None:  # a prediction model: beside the exact values of the policy it evaluated, where known
        reference, title = _target_values(model, env), "true utilities of the evaluated policy"
    else:
        reference, title = (solution.V if solution is not None else None), "optimal utilities"
    right = text.value_picture(layout, text.utilities(layout, reference, gamma)) if reference is not None else ""
    picture = text.side_by_side(
        text.value_picture(layout, text.utilities(layout, values, gamma)),
        right,
        titles=("learned utilities U = R + gamma V", title if right else ""),
    )
    lines.append(_fitting(picture, "the utilities"))
    notes = _prediction_notes(model, values, reference) if policy is None else []
    if policy is not None and solution is not None:
        free = layout.start_states
        matches = int(optimal_actions(solution.Q)[free, policy[free]].sum())
        notes.append(f"{matches} of {free.size} free cells take an optimal action.")
        notes.append(ExactEvaluator(env, gamma, solution).start_value_note(policy))
    return "\n".join(lines), notes


def _target_values(model: Any, env: gym.Env) -> np.ndarray | None:
    """The exact V (dynamic programming) of the policy a prediction model evaluated, if the model holds it (an
    action table or action probabilities, not a callable) and the env has a model (Blackjack: sb3_mc's); else
    None."""
    table = getattr(model, "_table", None)
    target = getattr(model, "target_policy", None)
    if table is not None:
        policy = table - int(model.action_space.start)
    elif isinstance(target, (np.ndarray, list, tuple)) and np.ndim(target) == 2:
        policy = np.asarray(target, dtype=np.float64)
    else:
        return None
    try:
        exact = ExactEvaluator(env, float(model.gamma))
        return exact.values(policy) if exact.has_model else None
    except (ValueError, RuntimeError):
        return None


def _prediction_notes(model: Any, values: np.ndarray, exact: np.ndarray | None) -> list[str]:
    """How far a prediction model's estimates are from the exact values of its policy, over the visited states."""
    if exact is None:
        return []
    seen = np.flatnonzero(model.visited & np.isfinite(exact))
    if not seen.size:
        return []
    error = np.abs(values[seen] - exact[seen])
    worst = model.indexer.observation(int(seen[np.argmax(error)]))
    return [
        f"error against the exact values of the evaluated policy (dynamic programming), over the {seen.size} "
        f"visited states: mean {error.mean():.4f}, largest {error.max():.4f} (state {worst!r})"
    ]


def _fitting(picture: str, what: str) -> str:
    """`picture`, or a line saying where to see it when its lines are wider than TEXT_WIDTH (a large grid)."""
    width = max((len(line) for line in picture.splitlines()), default=0)
    if width <= TEXT_WIDTH:
        return picture
    return (
        f"({what} of this grid would print {width} characters a line; `sb3-mc show <model> --png <file>` draws it "
        "as a picture)"
    )


def _describe_table(model: Any, env: gym.Env, states: np.ndarray, solution: Any) -> tuple[str, list[str]]:
    """Blackjack's stick/hit chart (control models) and a table of the states where the policy acts."""
    from sb3_mc import text

    policy, values = learned_policy_and_values(model)
    unknown = ~model.visited
    lines = []
    if is_blackjack(env) and policy is not None:
        lines.append(text.blackjack_policy_text(policy, unknown))
        lines.append("")
    first = int(model.action_space.start)  # shown as the env's actions, not 0-based indices
    names = [str(first + a) for a in range(int(model.action_space.n))] if first else None
    lines.append(
        text.state_table(
            model.indexer,
            values,
            policy,
            action_names=names,
            counts=_state_counts(model),
            max_rows=40,
            states=states,
            unknown=unknown,
        )
    )
    notes = []
    if policy is not None and is_blackjack(env):
        notes.extend(ExactEvaluator(env, float(model.gamma), solution).blackjack_notes(policy))
    elif solution is not None and policy is not None:
        notes.extend(_optimality_notes(policy, env, states, solution, float(model.gamma)))
    elif policy is None:
        notes.extend(_prediction_notes(model, values, _target_values(model, env)))
    return "\n".join(lines), notes


def _optimality_notes(policy: np.ndarray, env: gym.Env, states: np.ndarray, solution: Any, gamma: float) -> list[str]:
    """The policy's exact value from the env's own start beside the optimum, and the share of optimal actions."""
    exact = ExactEvaluator(env, gamma, solution)
    share = exact.optimal_action_share(policy, states)
    return [
        exact.start_value_note(policy),
        f"the greedy action is optimal in {share:.0%} of the {states.size} states the agent can be in",
    ]


def _state_counts(model: Any) -> np.ndarray:
    counts = model.visit_counts
    return counts.sum(axis=1) if counts.ndim == 2 else counts


def save_png(model: Any, env: gym.Env, solution: Any, png: str, title: str) -> str:
    """The model as a picture: grid heatmaps (beside the optimum), Blackjack's policy panels, or V per state."""
    from sb3_mc import plots, text

    layout = text.grid_layout(env)
    policy, values = learned_policy_and_values(model)
    if layout is not None:
        heading = f"{type(model).__name__} on {title}"
        if policy is not None and solution is not None:
            return str(
                plots.save_grid_comparison(
                    layout, values, policy, solution.V, solution.policy, png, title=heading, optimal_q=solution.Q
                )
            )
        exact = _target_values(model, env) if policy is None else None
        if exact is not None:  # a prediction model, beside the exact values of the policy it evaluated
            return str(
                plots.save_grid_comparison(
                    layout, values, None, exact, None, png, title=heading, reference_title=EXACT_TARGET_TITLE
                )
            )
        return str(plots.save_grid_heatmap(layout, values, policy, png, title=title))
    if is_blackjack(env) and policy is not None:
        return str(plots.save_blackjack_policy(policy, png, values=values, title=title))
    return str(plots.save_value_table_plot(values, png, title=title))
