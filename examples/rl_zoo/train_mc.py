"""Train MonteCarloControl with RL Zoo: the algorithm joins RL Zoo's `ALGOS` under the name "mc".

    python examples/rl_zoo/train_mc.py --algo mc --env GridWorld4x3-v0 --gym-packages envs \
        --conf-file examples/rl_zoo/mc.yml -f runs/zoo

Every other RL Zoo option works as usual (`--eval-freq`, `--seed`, `--tensorboard-log`, `-n`, ...).
"""

from rl_zoo3 import ALGOS
from rl_zoo3.train import train

from sb3_mc import MonteCarloControl

ALGOS["mc"] = MonteCarloControl

if __name__ == "__main__":
    train()
