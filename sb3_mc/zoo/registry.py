"""Put MonteCarloControl into RL Zoo's tables under the name "mc": the algorithms, the samplers and the converters.

RL Zoo looks an algorithm up by name in three module-level dicts: `rl_zoo3.utils.ALGOS` (train, enjoy and the other
scripts build `--algo`'s choices from it and call `ALGOS[algo](...)` or `ALGOS[algo].load(...)`),
`rl_zoo3.hyperparams_opt.HYPERPARAMS_SAMPLER` (`-optimize` samples each trial with it) and `HYPERPARAMS_CONVERTER`
(`--storage ... --study-name ... --trial-id N` turns a stored trial's params into hyperparameters). Adding to those
dicts in place reaches every module that imported them. RL Zoo and the algorithm (torch) are imported only here,
when `register` runs.
"""

from __future__ import annotations

from sb3_mc.zoo.sampler import convert_mc_params, sample_mc_params

ALGO = "mc"
INSTALL = "pip install 'sb3-mc[zoo]'"


def register() -> None:
    """Make "mc" known to RL Zoo (calling it again changes nothing); ImportError says what to install."""
    from sb3_mc.mc_control import MonteCarloControl  # here, so that a mistyped command line is refused at once

    try:
        from rl_zoo3 import hyperparams_opt, utils
    except ImportError as error:
        raise ImportError(f"RL Zoo (rl_zoo3) is needed: {INSTALL} ({error})") from error
    utils.ALGOS[ALGO] = MonteCarloControl
    hyperparams_opt.HYPERPARAMS_SAMPLER[ALGO] = sample_mc_params
    # RL Zoo leaves this dict unannotated, so mypy takes its converters' parameter name `sampled_params` as part of
    # the type; RL Zoo calls them positionally
    hyperparams_opt.HYPERPARAMS_CONVERTER[ALGO] = convert_mc_params  # type: ignore[assignment]
