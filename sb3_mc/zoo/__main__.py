"""`python -m sb3_mc.zoo train|enjoy ...`: the same as `sb3-mc-zoo`."""

from sb3_mc.zoo.cli import main

if __name__ == "__main__":
    raise SystemExit(main())
