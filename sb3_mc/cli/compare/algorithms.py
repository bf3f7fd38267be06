"""The algorithms `sb3-mc compare` can run: names to classes, and what each needs (action spaces, policy, defaults).

An algorithm is named in `--algos` (and as a section of `--config`) in one of three ways:

- a Monte Carlo algorithm of this package: `mc`, `mc-off-policy` (tabular observations, true returns);
- a Stable-Baselines3 or sb3-contrib algorithm by its lower-case name (`a2c`, `qrdqn`, `trpo`, ...): these learn
  on one-hot observations (`sb3_mc.cli.compare.one_hot`); the sb3-contrib ones need `pip install 'sb3-mc[contrib]'`;
- any `BaseAlgorithm` subclass as `module:Class` (the module is imported here and again in every worker).

Nothing here imports torch or Stable-Baselines3 at import time (the command line's parser reads `ALGOS`); a class
is imported when `load_class` is called.
"""

from __future__ import annotations

import importlib
import inspect
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from sb3_mc.cli.shared import CliError

if TYPE_CHECKING:
    from gymnasium import spaces
    from stable_baselines3.common.base_class import BaseAlgorithm

__all__ = [
    "ALGOS",
    "CONTRIB_INSTALL",
    "CUSTOM_DEFAULTS",
    "DEFAULT_ALGOS",
    "KNOWN",
    "TABULAR_ALGOS",
    "Algorithm",
    "algorithm",
    "check_action_space",
    "constructor_arguments",
    "is_custom",
    "load_class",
    "normalise_name",
]

CONTRIB_INSTALL = "pip install 'sb3-mc[contrib]'"
CUSTOM_DEFAULTS: dict[str, Any] = {"n_envs": 1}  # the config section of a module:Class algorithm unless told
_DISCRETE = ("Discrete",)
_CONTINUOUS = ("Box",)
_ON_POLICY_SPACES = ("Box", "Discrete", "MultiDiscrete", "MultiBinary")


@dataclass(frozen=True)
class Algorithm:
    """What `compare` knows of one algorithm.

    :param name: its name in `--algos` and in the config
    :param module: the module that holds its class
    :param class_name: the class's name in that module
    :param policy: the policy it is built with (not a config setting)
    :param action_spaces: the gymnasium space classes its actions may come from (empty: its constructor decides)
    :param defaults: its config section's defaults (`n_envs`, `reward_scale`, constructor arguments)
    :param tabular: True for a Monte Carlo algorithm (tabular observations), False for a deep one (one-hot)
    :param package: the distribution that provides it, for the install hint
    :param refusal: why compare cannot run it at all (None: it can)
    """

    name: str
    module: str
    class_name: str
    policy: str = "MlpPolicy"
    action_spaces: tuple[str, ...] = _ON_POLICY_SPACES
    defaults: dict[str, Any] = field(default_factory=lambda: {"n_envs": 1})
    tabular: bool = False
    package: str = "stable-baselines3"
    refusal: str | None = None

    @property
    def qualified(self) -> str:
        return f"{self.module}:{self.class_name}"


def _sb3(name: str, module: str, class_name: str, **facts: Any) -> Algorithm:
    return Algorithm(name, module, class_name, **facts)


def _contrib(name: str, class_name: str, **facts: Any) -> Algorithm:
    return Algorithm(name, "sb3_contrib", class_name, package="sb3-contrib", **facts)


_KNOWN_LIST = [
    # MonteCarloControl with its own defaults (exploring starts, first visit, recency-weighted averages);
    # 16 copies of the native GridWorldVecEnv for the grid worlds, a DummyVecEnv of 16 otherwise.
    Algorithm(
        "mc", "sb3_mc", "MonteCarloControl", "TabularPolicy", _DISCRETE, {"n_envs": 16}, tabular=True, package="sb3-mc"
    ),
    # OffPolicyMonteCarloControl with its own defaults (epsilon-greedy behaviour, weighted importance sampling),
    # on the same envs as mc.
    Algorithm(
        "mc-off-policy",
        "sb3_mc",
        "OffPolicyMonteCarloControl",
        "TabularPolicy",
        _DISCRETE,
        {"n_envs": 16},
        tabular=True,
        package="sb3-mc",
    ),
    # PPO: SB3's defaults except a shorter rollout (4 envs x 256 steps = 1024 steps per update, about 150
    # episodes of the 4x3 world) and a small entropy bonus.
    _sb3(
        "ppo",
        "stable_baselines3",
        "PPO",
        defaults={
            "n_envs": 4,
            "learning_rate": 3e-4,
            "n_steps": 256,
            "batch_size": 64,
            "n_epochs": 10,
            "gae_lambda": 0.95,
            "clip_range": 0.2,
            "ent_coef": 0.01,
        },
    ),
    # DQN: a linearly decaying learning rate (the Q gaps that decide the optimal policy are about 0.02, smaller
    # than the noise of a constant step); the rewards halved in training (reward_scale) so that TD errors stay
    # below 1, where SB3's Huber loss is a squared loss: with errors beyond 1 (the -1 of the stairs) the clipped
    # gradient biases Q towards the median outcome, which overrates (1, 2) UP by about 0.09 and turns (2, 2) UP
    # instead of LEFT; and no hidden layers (net_arch []): a linear Q on one-hot inputs is a table of Q(s, a)
    # trained by Adam. With SB3's [64, 64] the updates of the often visited cells drag the Q values of the
    # rarely visited ones and the greedy action of the off-path cells keeps flipping.
    _sb3(
        "dqn",
        "stable_baselines3",
        "DQN",
        action_spaces=_DISCRETE,
        defaults={
            "n_envs": 1,
            "reward_scale": 0.5,
            "learning_rate": "lin_1e-3",
            "buffer_size": 50_000,
            "learning_starts": 1000,
            "batch_size": 128,
            "train_freq": 4,
            "gradient_steps": 1,
            "target_update_interval": 500,
            "exploration_fraction": 0.3,
            "exploration_initial_eps": 1.0,
            "exploration_final_eps": 0.05,
            "policy_kwargs": {"net_arch": []},
        },
    ),
    # A2C: RL Zoo's hyperparams/a2c.yml, entry CartPole-v1 (8 envs, no entropy bonus; SB3's defaults otherwise).
    _sb3("a2c", "stable_baselines3", "A2C", defaults={"n_envs": 8, "ent_coef": 0.0}),
    # The continuous-action algorithms (a Box action space only): compare's tabular envs have Discrete actions,
    # so they are refused; their sections hold the library's defaults.
    _sb3("sac", "stable_baselines3", "SAC", action_spaces=_CONTINUOUS),
    _sb3("td3", "stable_baselines3", "TD3", action_spaces=_CONTINUOUS),
    _sb3("ddpg", "stable_baselines3", "DDPG", action_spaces=_CONTINUOUS),
    # QR-DQN: RL Zoo's hyperparams/qrdqn.yml, entry CartPole-v1 (its gamma 0.99 left out: gamma is shared).
    _contrib(
        "qrdqn",
        "QRDQN",
        action_spaces=_DISCRETE,
        defaults={
            "n_envs": 1,
            "learning_rate": 2.3e-3,
            "batch_size": 64,
            "buffer_size": 100_000,
            "learning_starts": 1000,
            "target_update_interval": 10,
            "train_freq": 256,
            "gradient_steps": 128,
            "exploration_fraction": 0.16,
            "exploration_final_eps": 0.04,
            "policy_kwargs": {"net_arch": [256, 256], "n_quantiles": 10},
        },
    ),
    # TRPO: RL Zoo's hyperparams/trpo.yml, entry CartPole-v1 (its gamma 0.99 left out: gamma is shared).
    _contrib(
        "trpo",
        "TRPO",
        defaults={
            "n_envs": 2,
            "n_steps": 512,
            "batch_size": 512,
            "cg_damping": 1e-3,
            "gae_lambda": 0.98,
            "learning_rate": 1e-3,
            "n_critic_updates": 20,
        },
    ),
    # ARS: RL Zoo's hyperparams/ars.yml, entry CartPole-v1 (a linear policy, 2 perturbations per update). ARS has
    # no discount: it maximises the undiscounted return of whole episodes, whatever the config's gamma.
    _contrib(
        "ars", "ARS", policy="LinearPolicy", action_spaces=("Box", "Discrete"), defaults={"n_envs": 1, "n_delta": 2}
    ),
    # RecurrentPPO: RL Zoo's hyperparams/ppo_lstm.yml, entry Acrobot-v1 without its observation normalisation
    # (one-hot inputs need none) and its gamma 0.99 (shared); its only discrete classic-control entry, CartPole's
    # being the partially observed CartPoleNoVel-v1. Its greedy table is what it does from a fresh LSTM state.
    _contrib(
        "recurrentppo",
        "RecurrentPPO",
        policy="MlpLstmPolicy",
        defaults={"n_envs": 16, "n_steps": 256, "gae_lambda": 0.94, "n_epochs": 4, "ent_coef": 0.0},
    ),
    _contrib(
        "maskableppo",
        "MaskablePPO",
        action_spaces=("Discrete", "MultiDiscrete", "MultiBinary"),
        refusal=(
            "MaskablePPO learns from the action masks of an env with an action_masks() method (or sb3-contrib's "
            "ActionMasker wrapper; sb3-contrib gives no all-valid default), and compare judges one greedy action "
            "per state without masks; on an env where every action is valid it is ppo"
        ),
    ),
    _contrib("tqc", "TQC", action_spaces=_CONTINUOUS),
    _contrib("crossq", "CrossQ", action_spaces=_CONTINUOUS),
]

KNOWN: dict[str, Algorithm] = {algo.name: algo for algo in _KNOWN_LIST}
ALGOS = tuple(KNOWN)  # every name --algos takes besides module:Class
DEFAULT_ALGOS = ("mc", "ppo", "dqn")  # what --algos runs unless told
TABULAR_ALGOS = tuple(name for name, algo in KNOWN.items() if algo.tabular)  # the Monte Carlo algorithms


def is_custom(name: str) -> bool:
    """True for a `module:Class` name."""
    return ":" in name


def normalise_name(name: str) -> str:
    """A known name in lower case (`A2C` is `a2c`); a `module:Class` as given."""
    return name if is_custom(name) else name.lower()


def _unknown(name: str) -> CliError:
    return CliError(
        f"unknown algorithm {name!r}: choose from {', '.join(ALGOS)}, or give a BaseAlgorithm subclass as module:Class"
    )


def _import_class(name: str) -> type:
    """The class named by `module:Class`; CliError if the module cannot be imported or has no such class."""
    module_name, _, class_name = name.partition(":")
    if not module_name or not class_name or ":" in class_name:
        raise CliError(
            f"algorithm {name!r}: give a BaseAlgorithm subclass as module:Class (for example stable_baselines3:A2C)"
        )
    try:
        module = importlib.import_module(module_name)
    except Exception as error:
        detail = str(error).strip().splitlines()[0] if str(error).strip() else ""
        raise CliError(
            f"algorithm {name!r}: cannot import its module {module_name!r} ({type(error).__name__}: {detail}); "
            "the module must be importable here and in every worker (put its folder on PYTHONPATH)"
        ) from None
    found = getattr(module, class_name, None)
    if found is None:
        raise CliError(f"algorithm {name!r}: module {module_name!r} has no attribute {class_name!r}")
    return found


def algorithm(name: str) -> Algorithm:
    """The facts of the algorithm `name` (a known name, any case, or `module:Class`); CliError for an unknown one.

    A `module:Class` is imported to tell a Monte Carlo algorithm (a `TabularMonteCarlo`: tabular envs, its
    `TabularPolicy`) from a deep one (one-hot observations, `MlpPolicy`); the constructor checks its action space.
    """
    if not is_custom(name):
        known = KNOWN.get(name.lower())
        if known is None:
            raise _unknown(name)
        return known
    cls = _import_class(name)
    from stable_baselines3.common.base_class import BaseAlgorithm

    if not (isinstance(cls, type) and issubclass(cls, BaseAlgorithm)):
        raise CliError(
            f"algorithm {name!r} is not a subclass of stable_baselines3's BaseAlgorithm; "
            "a module:Class algorithm must be one"
        )
    from sb3_mc.common.tabular_algorithm import TabularMonteCarlo

    module, _, class_name = name.partition(":")
    tabular = issubclass(cls, TabularMonteCarlo)
    policy = "TabularPolicy" if tabular else "MlpPolicy"
    aliases = getattr(cls, "policy_aliases", {})
    if policy not in aliases:
        raise CliError(f"algorithm {name!r} has no {policy!r} in its policy_aliases, the policy compare builds it with")
    return Algorithm(name, module, class_name, policy, (), dict(CUSTOM_DEFAULTS), tabular=tabular, package=module)


def load_class(algo: Algorithm) -> type[BaseAlgorithm]:
    """The class of `algo`; a CliError saying what to install when its package (sb3-contrib) is missing."""
    if algo.refusal is not None:
        raise CliError(f"{algo.name} is not supported by compare: {algo.refusal}")
    if algo.package == "sb3-contrib":
        try:
            module = importlib.import_module(algo.module)
        except ImportError:
            raise CliError(
                f"{algo.name} is sb3-contrib's {algo.class_name}, and sb3-contrib is not installed: {CONTRIB_INSTALL}"
            ) from None
        cls: type[BaseAlgorithm] = getattr(module, algo.class_name)
        return cls
    return _import_class(algo.qualified)


def check_action_space(algo: Algorithm, action_space: spaces.Space, env_id: str) -> None:
    """A CliError if `algo` cannot act in `action_space` (a continuous-action algorithm on Discrete actions)."""
    if not algo.action_spaces or type(action_space).__name__ in algo.action_spaces:
        return
    needs = " or ".join(algo.action_spaces)
    kind = " (continuous actions)" if algo.action_spaces == _CONTINUOUS else ""
    kind_name = type(action_space).__name__
    fits = [name for name, other in KNOWN.items() if other.refusal is None and kind_name in other.action_spaces]
    raise CliError(
        f"{algo.name} cannot run on {env_id}: it needs a {needs} action space{kind}, and {env_id}'s action space is "
        f"{action_space}; algorithms that fit: {', '.join(fits)} (or a module:Class that acts in it)"
    )


def constructor_arguments(cls: type, arguments: dict[str, Any]) -> dict[str, Any]:
    """The `arguments` that `cls`'s constructor takes (all of them if it takes **kwargs).

    So that the run's shared arguments (gamma, seed, ...) reach every algorithm that has them: ARS has no gamma.
    """
    parameters = inspect.signature(cls).parameters
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in parameters.values()):
        return dict(arguments)
    return {key: value for key, value in arguments.items() if key in parameters}
