"""mc's default hyperparameters for RL Zoo, per env id: what RL Zoo keeps in `hyperparams/<algo>.yml` for its own algos.

`python -m sb3_mc.zoo train --algo mc` reads them when no `--conf-file` is given (RL Zoo executes this file and
takes its `hyperparams`); `examples/rl_zoo/mc.yml` holds the same, as a YAML file to copy and edit. The keys are
MonteCarloControl's constructor arguments and RL Zoo's own (`policy`, `n_timesteps`, `n_envs`, `env_kwargs`, ...).
This file has no imports, so that executing it on its own gives the same dict.
"""

hyperparams = {
    "GridWorld4x3-v0": {
        "policy": "TabularPolicy",
        "n_timesteps": 500_000,
        "n_envs": 16,
        "gamma": 0.999,
        "env_kwargs": {"exploring_starts": True},
    },
    "GridWorld-v0": {
        "policy": "TabularPolicy",
        "n_timesteps": 500_000,
        "n_envs": 16,
        "gamma": 0.999,
        "env_kwargs": {"exploring_starts": True},
    },
    "FrozenLake-v1": {
        "policy": "TabularPolicy",
        "n_timesteps": 500_000,
        "n_envs": 8,
        "gamma": 1.0,
        "epsilon": 0.1,
        "exploring_starts": False,
    },
    "default": {
        "policy": "TabularPolicy",
        "n_timesteps": 200_000,
        "n_envs": 8,
    },
}
