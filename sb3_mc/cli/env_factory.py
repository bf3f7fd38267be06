"""The envs the commands make from an id: the training VecEnv of `train` and `compare`, and the plain env that
`show`, `evaluate` and the exact evaluation use.

Every failure of an env's constructor is a one-line `CliError` naming the env and its kwargs.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any, TypeVar

import gymnasium as gym

from sb3_mc.cli.shared import CliError, check_python_env_count, error_text, kwargs_text
from sb3_mc.common.exploring_starts import is_grid_world_id

if TYPE_CHECKING:
    from stable_baselines3.common.vec_env import VecEnv

__all__ = ["built", "make_eval_env", "make_python_vec_env", "make_train_env"]

T = TypeVar("T")


def make_train_env(
    env_id: str,
    env_kwargs: dict[str, Any],
    n_envs: int,
    seed: int | None,
    exploring: bool,
    option: str = "--n-envs",
) -> VecEnv:
    """The VecEnv a Monte Carlo model trains on: the native GridWorldVecEnv for grid worlds and BlackjackVecEnv for
    Blackjack-v1 (with its kwargs `sab`, `natural` or none), else a DummyVecEnv of the env made from its id.

    A non-tabular env, or more Python envs than fit (in number or in memory), is a CliError found before the
    DummyVecEnv is built.

    :param env_id: the env id (also `module:Id`)
    :param env_kwargs: the env's kwargs
    :param n_envs: how many copies
    :param seed: the VecEnv's seed
    :param exploring: whether episodes start in random states (exploring starts)
    :param option: the option that set `n_envs`, named in the message when there are too many
    """
    from sb3_mc.common.exploring_starts import make_env
    from sb3_mc.common.tabular_spaces import check_tabular_spaces

    if is_grid_world_id(env_id):
        from envs import GridWorldVecEnv

        kwargs = {"exploring_starts": True, **env_kwargs} if exploring else dict(env_kwargs)
        return built(lambda: GridWorldVecEnv(n_envs, seed=seed, **kwargs), env_id, env_kwargs, n_envs=n_envs)
    if env_id == "Blackjack-v1" and set(env_kwargs) <= {"sab", "natural"}:
        from envs import BlackjackVecEnv

        rules = {**gym.spec(env_id).kwargs, **env_kwargs}  # the id's registered rules unless told
        return built(
            lambda: BlackjackVecEnv(n_envs, seed=seed, exploring_starts=exploring, **rules),
            env_id,
            env_kwargs,
            n_envs=n_envs,
        )

    def make() -> gym.Env:
        return make_env(env_id, exploring_starts=exploring, **env_kwargs)

    probe = built(make, env_id, env_kwargs)
    try:
        check_tabular_spaces(probe.observation_space, probe.action_space)
    except ValueError as error:
        raise CliError(f"cannot train on {env_id}: {error}") from None
    finally:
        probe.close()
    return make_python_vec_env(make, env_id, env_kwargs, n_envs, seed, option)


def make_python_vec_env(
    make: Callable[[], gym.Env],
    env_id: str,
    env_kwargs: dict[str, Any],
    n_envs: int,
    seed: int | None,
    option: str = "--n-envs",
) -> VecEnv:
    """A DummyVecEnv of `n_envs` envs `make()`, refused (CliError) when they are too many or would not fit in memory.

    :param make: builds one env
    :param env_id: the env id, for the messages
    :param env_kwargs: its kwargs, for the messages
    :param n_envs: how many envs
    :param seed: the VecEnv's seed
    :param option: the option that set `n_envs`
    """
    from stable_baselines3.common.env_util import make_vec_env

    check_python_env_count(
        n_envs, lambda k: built(lambda: make_vec_env(make, n_envs=k), env_id, env_kwargs), env_id, option=option
    )
    return built(lambda: make_vec_env(make, n_envs=n_envs, seed=seed), env_id, env_kwargs, n_envs=n_envs)


def make_eval_env(env_id: str, env_kwargs: dict[str, Any], origin: str = "--env-kwargs") -> gym.Env:
    """The plain env, with a time limit if it has none (so that evaluating a policy that loops ends)."""
    from sb3_mc.common.time_limits import with_time_limit

    return built(lambda: with_time_limit(gym.make(env_id, **env_kwargs)), env_id, env_kwargs, origin=origin)


def built(
    build: Callable[[], T],
    env_id: str,
    env_kwargs: dict[str, Any],
    n_envs: int | None = None,
    origin: str = "--env-kwargs",
) -> T:
    """`build()`, with any exception it raises as a one-line CliError naming the env, its kwargs and `origin`."""
    what = f"{n_envs:,} copies of {env_id}" if n_envs and n_envs > 1 else env_id
    given = f" with {origin} {kwargs_text(env_kwargs)}" if env_kwargs else ""
    try:
        return build()
    except CliError:
        raise
    except MemoryError:
        raise CliError(f"cannot make {what}{given}: not enough memory; use fewer envs (--n-envs)") from None
    except Exception as error:
        raise CliError(f"cannot make {what}{given}: {error_text(error)}") from None
