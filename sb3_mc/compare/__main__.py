"""`python -m sb3_mc.compare ...`: the `sb3-mc compare` command on its own."""

import sys

from sb3_mc.cli.compare.cli import main

if __name__ == "__main__":
    sys.exit(main())
