"""`sb3-mc compare`: MonteCarloControl against SB3's PPO, DQN or any other algorithm on tabular envs, over seeds.

- `one_hot`: `OneHotObservation`, the wrapper that gives the deep algorithms one-hot observations;
- `algorithms`: the names --algos takes (SB3's, sb3-contrib's, module:Class) and each one's class, policy and defaults;
- `config`: the defaults (`DEFAULT_CONFIG`), a --config file read and checked, and the two merged;
- `runs`: one (algorithm, seed) run: its training env (`sb3_mc.cli.env_factory`'s, one-hot for the deep ones) and model;
- `evaluation`: the checkpoint metrics (`sb3_mc.cli.exact`'s exact scores, seeded returns) recorded as rows;
- `out_folder`: what an earlier comparison left in --out (for --resume) and the files written as runs finish;
- `backends`: running the runs in this process, a local process pool or Ray;
- `report`: runs.csv, curves.png and summary.md;
- `cli`: the `compare` subcommand's options (`add_parser`); `command`: the comparison they ask for.

The public names are re-exported by `sb3_mc.compare`; this package's `__init__` imports nothing, so that
the command line's parser can load `cli` without torch.
"""
