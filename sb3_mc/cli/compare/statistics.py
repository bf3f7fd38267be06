"""Statistics over the seeds of a comparison, after Agarwal et al., "Deep RL at the Edge of the Statistical
Precipice" (NeurIPS 2021): the interquartile mean, stratified bootstrap intervals, the probability of
improvement and performance profiles, in numpy (and scipy's `rankdata`).

The *interquartile mean* (IQM) is the mean of the values left when the lowest and the highest quarter are
dropped: of n sorted values, int(n / 4) at each end go and the rest count equally. This is
`scipy.stats.trim_mean(x, 0.25)`, what rliable computes, so a reviewer who runs rliable on `runs.csv` gets the
same figures (10 seeds: the middle 6; 5 seeds: the middle 3; fewer than 4: the plain mean).

*Stratified bootstrap*: the runs are resampled with replacement within each stratum (a task, here an env),
never across; the interval is the percentile interval of the statistic over `N_RESAMPLES` resamples drawn by a
numpy Generator seeded with `seed`, so the same values always give the same interval. A comparison has one env,
so one stratum: it is the plain bootstrap over seeds.

NaN is a missing run (left out); +-inf is a value like any other (a value gap of inf: a policy that never
ends at gamma = 1).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

__all__ = [
    "CONFIDENCE",
    "N_RESAMPLES",
    "Interval",
    "curve_bands",
    "improvement_interval",
    "iqm",
    "iqm_interval",
    "mean",
    "mean_interval",
    "performance_profile",
    "probability_of_improvement",
    "profile_bands",
    "stratified_bootstrap",
]

N_RESAMPLES = 10_000  # bootstrap resamples of an interval in summary.md
CONFIDENCE = 0.95
_CHUNK_CELLS = 4_000_000  # resampled values held at once (about 32 MB of float64)


@dataclass(frozen=True)
class Interval:
    """A point estimate and its bootstrap interval [low, high]."""

    estimate: float
    low: float
    high: float


# ------------------------------------------------------------------------------------ point statistics
def _iqm_weights(counts: np.ndarray, size: int) -> np.ndarray:
    """Weight of the i-th smallest of `counts` valid values (positions >= count weigh 0), summing to 1.

    :param counts: the number of valid values, any shape S
    :param size: the length of the sorted axis
    """
    k = counts[..., None]
    cut = k // 4
    position = np.arange(size)
    kept = (position >= cut) & (position < k - cut)
    return kept / np.maximum(k - 2 * cut, 1).astype(float)  # no valid value: nothing kept, all weights 0


def iqm(values: ArrayLike, axis: int = -1) -> Any:
    """The interquartile mean along `axis` (NaN left out; NaN where no value is left): a float for 1-D input.

    :param values: the values, any shape
    :param axis: the axis of the runs
    """
    array = np.moveaxis(np.asarray(values, dtype=float), axis, -1)
    ordered = np.sort(array, axis=-1)  # NaN sorts last
    counts = np.sum(~np.isnan(ordered), axis=-1)
    weights = _iqm_weights(counts, ordered.shape[-1])
    terms = np.zeros_like(ordered)
    np.multiply(weights, ordered, out=terms, where=weights > 0)  # 0 weight x inf is 0, not NaN
    result = np.where(counts > 0, terms.sum(axis=-1), np.nan)
    return float(result) if result.ndim == 0 else result


def mean(values: ArrayLike, axis: int = -1) -> Any:
    """The mean along `axis`, NaN left out (NaN where no value is left): a float for 1-D input.

    :param values: the values, any shape
    :param axis: the axis of the runs
    """
    array = np.asarray(values, dtype=float)
    valid = ~np.isnan(array)
    counts = valid.sum(axis=axis)
    with np.errstate(invalid="ignore", divide="ignore"):
        result = np.where(valid, array, 0.0).sum(axis=axis) / counts
    result = np.where(counts > 0, result, np.nan)
    return float(result) if result.ndim == 0 else result


def probability_of_improvement(x: ArrayLike, y: ArrayLike, higher_is_better: bool = True) -> float:
    """P(X > Y): the chance that a random run of X beats a random run of Y, ties counting 1/2.

    The Mann-Whitney U of X over Y divided by n m. With `higher_is_better=False` (a value gap, steps to
    the optimum) improving means a smaller value: P(X < Y) + P(X = Y) / 2.

    :param x: X's values (NaN left out)
    :param y: Y's values (NaN left out)
    :param higher_is_better: whether a larger value is the better one
    """
    a, b = _valid(x), _valid(y)
    if a.size == 0 or b.size == 0:
        return float("nan")
    return float(_improvement(a[None, :], b[None, :], higher_is_better)[0])


def _improvement(x: np.ndarray, y: np.ndarray, higher_is_better: bool) -> np.ndarray:
    """P(X > Y) of each row pair of x (B, n) and y (B, m), from the mid-ranks of the pooled row."""
    from scipy.stats import rankdata

    pooled = np.concatenate([x, y], axis=1)
    if not higher_is_better:
        pooled = -pooled
    n, m = x.shape[1], y.shape[1]
    ranks = rankdata(pooled, axis=1)[:, :n]  # ties share the mean of their ranks: a tie counts 1/2
    return (ranks.sum(axis=1) - n * (n + 1) / 2.0) / (n * m)


def performance_profile(scores: ArrayLike, taus: ArrayLike, higher_is_better: bool = True) -> np.ndarray:
    """The share of runs whose score is above each tau (or, with `higher_is_better=False`, at most tau).

    :param scores: one value per run (NaN left out)
    :param taus: the thresholds
    :param higher_is_better: False for a value that is better smaller: the share of runs at or below tau
    """
    values = _valid(scores)
    return _profile(values[None, :], np.asarray(taus, dtype=float), higher_is_better)[0]


def _profile(samples: np.ndarray, taus: np.ndarray, higher_is_better: bool) -> np.ndarray:
    """(B, T): the profile of each row of samples (B, n) at taus (T,)."""
    if samples.shape[1] == 0:
        return np.full((samples.shape[0], taus.size), np.nan)
    at_or_below = np.sum(samples[:, :, None] <= taus[None, None, :], axis=1)
    n = samples.shape[1]
    return (n - at_or_below) / n if higher_is_better else at_or_below / n  # as profile_bands counts


def _valid(values: ArrayLike) -> np.ndarray:
    array = np.asarray(values, dtype=float).ravel()
    return array[~np.isnan(array)]


# --------------------------------------------------------------------------------------- the bootstrap
def _draws(
    strata: Sequence[np.ndarray], statistic: Callable[[np.ndarray], np.ndarray], n_resamples: int, seed: int
) -> np.ndarray:
    """The statistic of `n_resamples` stratified resamples, (n_resamples, *statistic's shape).

    Each stratum (n_i, *rest) is resampled along its first axis, the strata concatenated along axis 1, and
    the statistic reduces axis 1 of (chunk, N, *rest); chunks keep memory bounded. One Generator, drawn from
    in a fixed order: the same input and seed give the same draws.
    """
    rng = np.random.default_rng(seed)
    cells = max(1, sum(int(np.prod(stratum.shape)) for stratum in strata))
    chunk = max(1, min(n_resamples, _CHUNK_CELLS // cells))
    results = []
    for start in range(0, n_resamples, chunk):
        size = min(chunk, n_resamples - start)
        parts = [stratum[rng.integers(0, len(stratum), size=(size, len(stratum)))] for stratum in strata]
        results.append(statistic(np.concatenate(parts, axis=1)))
    return np.concatenate(results, axis=0)


def _percentiles(draws: np.ndarray, confidence: float) -> tuple[np.ndarray, np.ndarray]:
    """The percentile interval of the draws along axis 0: order statistics (no interpolation, inf stays)."""
    alpha = (1.0 - confidence) / 2.0
    bounds = np.nanquantile(draws, [alpha, 1.0 - alpha], axis=0, method="inverted_cdf")
    return bounds[0], bounds[1]


def _strata(strata: Sequence[ArrayLike]) -> list[np.ndarray]:
    """The strata as float arrays, NaN left out; ValueError for none, or for an empty one."""
    arrays = [_valid(stratum) for stratum in strata]
    if not arrays or any(array.size == 0 for array in arrays):
        raise ValueError("every stratum needs at least one value that is not NaN")
    return arrays


def stratified_bootstrap(
    strata: Sequence[ArrayLike],
    statistic: Callable[[np.ndarray], np.ndarray],
    n_resamples: int = N_RESAMPLES,
    confidence: float = CONFIDENCE,
    seed: int = 0,
) -> Interval:
    """The statistic of all runs and its percentile bootstrap interval, resampling runs within each stratum.

    :param strata: the runs' values of each stratum (task), NaN left out
    :param statistic: maps (B, N) resampled values, the strata side by side, to (B,) (e.g. `lambda s: iqm(s, 1)`)
    :param n_resamples: bootstrap resamples
    :param confidence: the interval's coverage
    :param seed: the Generator's seed
    """
    arrays = _strata(strata)
    estimate = float(statistic(np.concatenate(arrays)[None, :])[0])
    low, high = _percentiles(_draws(arrays, statistic, n_resamples, seed), confidence)
    return Interval(estimate, float(low), float(high))


def iqm_interval(strata: Sequence[ArrayLike], **options: Any) -> Interval:
    """The IQM of all runs with its stratified bootstrap interval (options: those of `stratified_bootstrap`).

    :param strata: the runs' values of each stratum
    """
    return stratified_bootstrap(strata, lambda sample: iqm(sample, axis=1), **options)


def mean_interval(strata: Sequence[ArrayLike], **options: Any) -> Interval:
    """The mean of all runs with its stratified bootstrap interval (options: those of `stratified_bootstrap`).

    :param strata: the runs' values of each stratum
    """
    return stratified_bootstrap(strata, lambda sample: mean(sample, axis=1), **options)


def improvement_interval(
    x_strata: Sequence[ArrayLike],
    y_strata: Sequence[ArrayLike],
    higher_is_better: bool = True,
    n_resamples: int = N_RESAMPLES,
    confidence: float = CONFIDENCE,
    seed: int = 0,
) -> Interval:
    """P(X > Y), averaged over the strata, with its bootstrap interval: X's and Y's runs resampled
    independently within each stratum.

    :param x_strata: X's values per stratum
    :param y_strata: Y's values per stratum, in the same order
    :param higher_is_better: whether a larger value is the better one
    :param n_resamples: bootstrap resamples
    :param confidence: the interval's coverage
    :param seed: the Generator's seed
    """
    xs, ys = _strata(x_strata), _strata(y_strata)
    if len(xs) != len(ys):
        raise ValueError(f"X has {len(xs)} strata and Y {len(ys)}: give both the same tasks")
    estimate = float(np.mean([probability_of_improvement(x, y, higher_is_better) for x, y in zip(xs, ys, strict=True)]))
    rng = np.random.default_rng(seed)
    chunk = max(1, min(n_resamples, _CHUNK_CELLS // max(1, max(x.size + y.size for x, y in zip(xs, ys, strict=True)))))
    draws = []
    for start in range(0, n_resamples, chunk):
        size = min(chunk, n_resamples - start)
        per_stratum = [
            _improvement(
                x[rng.integers(0, x.size, size=(size, x.size))],
                y[rng.integers(0, y.size, size=(size, y.size))],
                higher_is_better,
            )
            for x, y in zip(xs, ys, strict=True)
        ]
        draws.append(np.mean(per_stratum, axis=0))
    low, high = _percentiles(np.concatenate(draws), confidence)
    return Interval(estimate, float(low), float(high))


def profile_bands(
    strata: Sequence[ArrayLike],
    taus: ArrayLike,
    higher_is_better: bool = True,
    n_resamples: int = 2_000,
    confidence: float = CONFIDENCE,
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The performance profile of all runs at each tau, and its pointwise bootstrap band (low, high).

    :param strata: the runs' scores per stratum (all runs pooled: each run counts once)
    :param taus: the thresholds
    :param higher_is_better: see `performance_profile`
    :param n_resamples: bootstrap resamples
    :param confidence: the band's pointwise coverage
    :param seed: the Generator's seed
    """
    arrays, grid = _strata(strata), np.asarray(taus, dtype=float)
    pooled = np.concatenate(arrays)
    profile = performance_profile(pooled, grid, higher_is_better)
    # A resample is how often it takes each run: with the runs sorted, the share at or below tau is a cumulative
    # count read at tau's place, so a chunk costs (runs + taus) per resample, not runs x taus.
    order = np.argsort(pooled, kind="stable")
    at_or_below = np.searchsorted(pooled[order], grid, side="right")
    offsets = np.cumsum([0, *(a.size for a in arrays[:-1])])
    total = pooled.size
    rng = np.random.default_rng(seed)
    chunk = max(1, min(n_resamples, _CHUNK_CELLS // max(1, total + grid.size)))
    draws = []
    for start in range(0, n_resamples, chunk):
        size = min(chunk, n_resamples - start)
        picks = np.concatenate(
            [offset + rng.integers(0, a.size, size=(size, a.size)) for offset, a in zip(offsets, arrays, strict=True)],
            axis=1,
        )
        rows = np.arange(size)[:, None] * total
        counts = np.bincount((rows + picks).ravel(), minlength=size * total).reshape(size, total)[:, order]
        cumulative = np.concatenate([np.zeros((size, 1)), np.cumsum(counts, axis=1)], axis=1)
        count = cumulative[:, at_or_below]
        draws.append((total - count) / total if higher_is_better else count / total)
    low, high = _percentiles(np.concatenate(draws), confidence)
    return profile, low, high


def curve_bands(
    values: ArrayLike, n_resamples: int = 1_000, confidence: float = CONFIDENCE, seed: int = 0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The IQM over seeds at each checkpoint and its pointwise bootstrap band, resampling whole seeds.

    :param values: (seeds, checkpoints), NaN where a seed has no finite value
    :param n_resamples: bootstrap resamples
    :param confidence: the band's pointwise coverage
    :param seed: the Generator's seed
    """
    matrix = np.asarray(values, dtype=float)
    line = np.asarray(iqm(matrix, axis=0), dtype=float)
    if matrix.shape[0] == 0:
        return line, line.copy(), line.copy()
    draws = _draws([matrix], lambda sample: np.asarray(iqm(sample, axis=1)), n_resamples, seed)
    with warnings.catch_warnings():  # "All-NaN slice": a checkpoint where no seed has a finite value
        warnings.simplefilter("ignore", RuntimeWarning)
        low, high = _percentiles(draws, confidence)
    return line, low, high
