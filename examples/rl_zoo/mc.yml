# RL Zoo hyperparameters for MonteCarloControl ("mc"); keys are MonteCarloControl's constructor arguments.
GridWorld4x3-v0:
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
