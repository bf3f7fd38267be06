"""The Optuna search space of mc for RL Zoo's `-optimize` (its `HYPERPARAMS_SAMPLER` and `HYPERPARAMS_CONVERTER`).

It searches what changes how fast Monte Carlo control learns: how returns are averaged (recency-weighted sample
averages with `recency` 0-3, or a constant step size `alpha`), the exploration `epsilon`, how many finished episodes
each update waits for and first- against every-visit returns. `gamma`, `exploring_starts` and the rest stay as
configured: gamma defines the task rather than the learner, and exploring starts need an env that can give them.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import optuna

AVERAGING = ("sample_average", "constant")
RECENCY = (0, 3)
ALPHA = (0.01, 0.5)
EPSILONS = (0.0, 0.01, 0.05, 0.1, 0.2)
EPISODES_PER_UPDATE = (1, 4, 16, 64, None)


def sample_mc_params(
    trial: optuna.Trial, n_actions: int = 0, n_envs: int = 1, additional_args: dict[str, Any] | None = None
) -> dict[str, Any]:
    """MonteCarloControl keyword arguments for one trial (RL Zoo's sampler signature; the last three are unused).

    `recency` is searched only with sample averages and `alpha` only with a constant step size, because the
    algorithm ignores recency when alpha is set.
    """
    params: dict[str, Any] = {"averaging": trial.suggest_categorical("averaging", AVERAGING)}
    if params["averaging"] == "constant":
        params["alpha"] = trial.suggest_float("alpha", *ALPHA, log=True)
    else:
        params["recency"] = trial.suggest_int("recency", *RECENCY)
    params["epsilon"] = trial.suggest_categorical("epsilon", EPSILONS)
    params["episodes_per_update"] = trial.suggest_categorical("episodes_per_update", EPISODES_PER_UPDATE)
    params["first_visit"] = trial.suggest_categorical("first_visit", (True, False))
    return convert_mc_params(params)


def convert_mc_params(params: dict[str, Any]) -> dict[str, Any]:
    """MonteCarloControl keyword arguments from a trial's params (RL Zoo's converter, used by `--trial-id`)."""
    kwargs = {key: value for key, value in params.items() if key != "averaging"}
    if params["averaging"] == "sample_average":
        kwargs["alpha"] = None
    return kwargs
