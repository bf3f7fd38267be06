"""Train MonteCarloControl with RL Zoo: the same as `python -m sb3_mc.zoo train ...` (or `sb3-mc-zoo train ...`).

    python examples/rl_zoo/train_mc.py --algo mc --env GridWorld4x3-v0 --gym-packages envs \
        --conf-file examples/rl_zoo/mc.yml -f runs/zoo

Kept for the commands that name this file; `sb3_mc.zoo` registers "mc" with RL Zoo and runs its train, so every
RL Zoo option works (`--eval-freq`, `--save-freq`, `-optimize`, `-params`, ...). Enjoy: `python -m sb3_mc.zoo enjoy`.
"""

import sys

from sb3_mc.zoo import main

if __name__ == "__main__":
    sys.exit(main(["train", *sys.argv[1:]]))
