# RL Zoo hyperparameters for MonteCarloControl ("mc"): the same as sb3_mc/zoo/defaults.py, which
# `python -m sb3_mc.zoo train --algo mc` reads when no --conf-file is given; copy this file to change them.
# Keys are MonteCarloControl's constructor arguments and RL Zoo's own (policy, n_timesteps, n_envs, env_kwargs).
# A command-line --env-kwargs replaces env_kwargs as a whole: repeat exploring_starts:True there.
GridWorld4x3-v0:
  policy: TabularPolicy
  n_timesteps: !!float 5e5
  n_envs: 16
  gamma: 0.999
  env_kwargs:
    exploring_starts: true

GridWorld-v0:
  policy: TabularPolicy
  n_timesteps: !!float 5e5
  n_envs: 16
  gamma: 0.999
  env_kwargs:
    exploring_starts: true

FrozenLake-v1:
  policy: TabularPolicy
  n_timesteps: !!float 5e5
  n_envs: 8
  gamma: 1.0
  epsilon: 0.1
  exploring_starts: false

default:
  policy: TabularPolicy
  n_timesteps: !!float 2e5
  n_envs: 8
