"""`python -m sb3_mc`: the same command line as `sb3-mc`."""

from sb3_mc.cli import main

if __name__ == "__main__":
    raise SystemExit(main())
