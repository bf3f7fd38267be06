"""MonteCarloControl in RL Zoo (rl_zoo3) as "mc": its train, enjoy and Optuna tuning through the project's commands.

- `registry`: `register()` adds "mc" to RL Zoo's algorithm, sampler and converter tables (RL Zoo is imported
  only then; without it an ImportError says `pip install 'sb3-mc[zoo]'`);
- `sampler`: the Optuna search space of `-optimize`;
- `defaults`: mc's default hyperparameters per env id (what `--conf-file` gives when omitted);
- `cli`: `sb3-mc-zoo train|enjoy ...` and `python -m sb3_mc.zoo ...`, which run RL Zoo's own scripts.
"""

from sb3_mc.zoo.cli import main, zoo_arguments
from sb3_mc.zoo.registry import ALGO, INSTALL, register
from sb3_mc.zoo.sampler import convert_mc_params, sample_mc_params

__all__ = ["ALGO", "INSTALL", "convert_mc_params", "main", "register", "sample_mc_params", "zoo_arguments"]
