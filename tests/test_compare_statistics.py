"""The statistics over seeds of `sb3-mc compare` (sb3_mc.cli.compare.statistics) against hand-computed cases,
and the lines of summary.md that use them."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import trim_mean
from test_compare import ENV, PNG_SIGNATURE, compare

from sb3_mc.cli.compare import statistics as st
from sb3_mc.cli.compare.report import Settings, read_rows, summary_markdown

INF = math.inf


# ------------------------------------------------------------------------------------------------ IQM
def test_iqm_of_four_and_eight_values_is_the_mean_of_the_middle_half():
    assert st.iqm([4, 1, 3, 2]) == 2.5  # (2 + 3) / 2
    assert st.iqm([0, 10, 20, 1000]) == 15.0  # the outlier is not in the middle half
    assert st.iqm([1, 2, 3, 4, 5, 6, 7, 800]) == 4.5  # (3 + 4 + 5 + 6) / 4
    for values in ([4, 1, 3, 2], [0, 10, 20, 1000], [1, 2, 3, 4, 5, 6, 7, 800]):
        assert st.iqm(values) == pytest.approx(trim_mean(values, 0.25))  # n a multiple of 4: as rliable


def test_iqm_of_other_counts_drops_a_quarter_rounded_down_at_each_end_as_rliable():
    assert st.iqm([100, 0, 6, 1, 5]) == 4.0  # n = 5: one dropped at each end, (1 + 5 + 6) / 3
    assert st.iqm([0, 6, 12, 18, 24, 30]) == 15.0  # n = 6: one at each end, (6 + 12 + 18 + 24) / 4
    assert st.iqm([0, 3, 12]) == 5.0  # n = 3: none dropped, the mean
    assert st.iqm([9, 0, 1, 2, 3, 4, 5, 6, 7, 1000]) == 4.5  # n = 10 (the docs' run): the middle 6, (2 + ... + 7) / 6
    for values in ([100, 0, 6, 1, 5], [0, 6, 12, 18, 24, 30], [0, 3, 12], [9, 0, 1, 2, 3, 4, 5, 6, 7, 1000]):
        assert st.iqm(values) == pytest.approx(trim_mean(values, 0.25))


def test_iqm_leaves_nan_out_and_takes_an_axis_and_infinities():
    assert st.iqm([math.nan, 4, 1, 3, 2]) == 2.5
    assert math.isnan(st.iqm([math.nan, math.nan]))
    np.testing.assert_array_equal(st.iqm([[1, 10], [2, 20], [3, math.nan]], axis=0), [2.0, 15.0])
    assert st.iqm([1, 2, 3, 4, INF]) == 3.0  # an infinite value outside the middle half weighs 0
    assert st.iqm([1, 2, INF, INF]) == INF
    assert st.mean([1, 2, math.nan, 6]) == 3.0


# ---------------------------------------------------------------------------------- improvement
def test_probability_of_improvement_counts_ties_as_one_half():
    # x = [1, 2, 3] against y = [2, 2]: 1 loses twice, 2 ties twice, 3 wins twice: (0 + 1 + 2) / 6
    assert st.probability_of_improvement([1, 2, 3], [2, 2]) == 0.5
    # x = [3, 5] against y = [1, 3, 4]: 3 beats 1, ties 3, loses to 4; 5 beats all three: 4.5 / 6
    assert st.probability_of_improvement([3, 5], [1, 3, 4]) == 0.75
    assert st.probability_of_improvement([3, 5], [1, 3, 4], higher_is_better=False) == 0.25  # smaller wins
    # a run that never got there (inf) loses to any that did and ties with another that did not
    assert st.probability_of_improvement([10, INF], [INF, INF], higher_is_better=False) == 0.75
    assert math.isnan(st.probability_of_improvement([], [1.0]))


# ---------------------------------------------------------------------------------------- bootstrap
def test_an_interval_is_degenerate_when_every_value_is_equal():
    for get in (st.iqm_interval, st.mean_interval):
        interval = get([[0.7] * 5])
        assert interval.low == interval.estimate == interval.high == pytest.approx(0.7)
    assert st.improvement_interval([[1.0, 1.0]], [[1.0, 1.0, 1.0]]) == st.Interval(0.5, 0.5, 0.5)


def test_an_interval_of_two_values_spans_them():
    # resampled means of [0, 1] are 0, 1/2, 1 with chances 1/4, 1/2, 1/4: the 2.5% and 97.5% points are 0 and 1
    assert st.mean_interval([[0.0, 1.0]]) == st.Interval(0.5, 0.0, 1.0)
    assert st.iqm_interval([[0.0, 1.0]]) == st.Interval(0.5, 0.0, 1.0)  # of 2 values the IQM is the mean


def test_the_bootstrap_resamples_within_each_stratum():
    # one stratum of zeros, one of ones: every stratified resample has three of each, so its mean is 1/2
    assert st.mean_interval([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]]) == st.Interval(0.5, 0.5, 0.5)
    pooled = st.mean_interval([[0.0, 0.0, 0.0, 1.0, 1.0, 1.0]])
    assert pooled.estimate == 0.5 and pooled.low < 0.5 < pooled.high
    with pytest.raises(ValueError, match="every stratum needs at least one value"):
        st.mean_interval([[1.0], [math.nan]])


def test_the_bootstrap_is_reproducible_with_a_seed():
    values = [[0.3, 1.7, 2.2, 0.9, 4.1, 3.3, 2.8]]
    first = st.iqm_interval(values, seed=3)
    assert st.iqm_interval(values, seed=3) == first
    assert st.iqm_interval(values, seed=4) != first  # another seed, other resamples
    assert first.estimate == pytest.approx(st.iqm(values[0])) and first.low < first.estimate < first.high
    assert st.improvement_interval([[1, 2, 3]], [[2, 2]], seed=5) == st.improvement_interval(
        [[1, 2, 3]], [[2, 2]], seed=5
    )


# ---------------------------------------------------------------------------------------- profiles
def test_performance_profile_at_given_taus():
    scores = [0.1, 0.5, 0.5, 0.9]
    taus = [0.0, 0.5, 0.9, 1.0]
    np.testing.assert_array_equal(st.performance_profile(scores, taus), [1.0, 0.25, 0.0, 0.0])  # score > tau
    np.testing.assert_array_equal(st.performance_profile(scores, taus, higher_is_better=False), [0, 0.75, 1, 1])
    profile, low, high = st.profile_bands([[2.0, 2.0, 2.0]], [1.0, 2.0, 3.0])
    for array in (profile, low, high):  # equal runs: the band is the profile itself
        np.testing.assert_array_equal(array, [1.0, 0.0, 0.0])
    # two strata: above tau = 1 there are always the 2 runs of the second, never one of the first: 2 of 6
    profile, low, high = st.profile_bands([[0.1, 0.5, 0.5, 0.9], [2.0, 3.0]], [1.0, 2.5])
    assert profile[0] == low[0] == high[0] == pytest.approx(2 / 6)
    assert (profile[1], low[1], high[1]) == pytest.approx((1 / 6, 0.0, 2 / 6))  # no, one or two 3s of the second


def test_curve_bands_resample_whole_seeds():
    values = np.array([[1.0, 5.0, math.nan], [2.0, 5.0, math.nan], [3.0, 5.0, math.nan]])
    line, low, high = st.curve_bands(values)
    np.testing.assert_allclose(line[:2], [2.0, 5.0])  # IQM of (1, 2, 3): fewer than 4 values, the mean
    assert low[0] < 2.0 < high[0] and low[1] == high[1] == 5.0 and np.isnan(line[2:]).all()


# ------------------------------------------------------------------------------------------- summary.md
def run_rows(algo: str, seed: int, fractions, walls, gap: float, final_return: float) -> list[dict]:
    """Rows of one run at 100, 200, 300 steps; its final value gap and final eval return as given."""
    rows = []
    for index, (fraction, wall) in enumerate(zip(fractions, walls, strict=True)):
        last = index == len(fractions) - 1
        rows.append(
            {
                "algo": algo,
                "seed": seed,
                "timesteps": 100 * (index + 1),
                "wall_time_s": wall,
                "policy_value": 1.0 - (gap if last else 0.5),
                "optimal_value": 1.0,
                "optimal_action_fraction": fraction,
                "eval_return_mean": final_return if last else 0.0,
                "eval_return_std": 0.0,
            }
        )
    return rows


def settings_of(algos: list[str]) -> Settings:
    return Settings(
        env_id=ENV,
        env_kwargs={},
        algos=algos,
        seeds=[0, 1],
        timesteps=300,
        eval_every=100,
        eval_episodes=1,
        backend="local",
        workers=1,
        config={"gamma": 0.999},
    )


HAND_MADE = [
    # mc: optimal from 200 steps (0.2 s) in seed 0 and from 300 (0.4 s) in seed 1; both end optimal
    *run_rows("mc", 0, [0.5, 1.0, 1.0], [0.1, 0.2, 0.3], gap=0.0, final_return=0.8),
    *run_rows("mc", 1, [0.5, 0.5, 1.0], [0.1, 0.3, 0.4], gap=0.0, final_return=0.6),
    # a2c: never optimal in seed 0 (which ends with a gap of 0.5), optimal at its first checkpoint in seed 1
    *run_rows("a2c", 0, [0.5, 0.5, 0.5], [1.0, 2.0, 3.0], gap=0.5, final_return=0.7),
    *run_rows("a2c", 1, [1.0, 1.0, 1.0], [1.0, 2.0, 3.0], gap=0.0, final_return=0.9),
]


def test_summary_of_hand_made_runs_has_the_hand_computed_statistics():
    text = summary_markdown(settings_of(["mc", "a2c"]), HAND_MADE, [], has_model=True)
    lines = text.splitlines()
    # two values a, b: IQM = mean = (a + b) / 2, and the 95% interval is [min, max] (see the test above)
    assert "| mc | 2 | 0.7000 [0.6000, 0.8000] | 0.7000 [0.6000, 0.8000] | 0.0000 [0.0000, 0.0000] " in text
    assert "| a2c | 2 | 0.8000 [0.7000, 0.9000] | 0.8000 [0.7000, 0.9000] | 0.2500 [0.0000, 0.5000] " in text
    # steps to the optimal policy over the runs that reached it; between: the checkpoints before (100, 200; 0)
    mc = "| mc | 2/2 | 250 [200, 300] | 250 [200, 300] | 0.30 [0.20, 0.40] | 0.30 [0.20, 0.40] "
    a2c = "| a2c | 1/2 | 100 [100, 100] | 100 [100, 100] | 1.00 [1.00, 1.00] | 1.00 [1.00, 1.00] "
    assert mc + "| 150 - 250; 0.20 - 0.30 |" in lines and a2c + "| 0 - 100; 0.00 - 1.00 |" in lines
    # P(mc > a2c): returns (0.8, 0.6) vs (0.7, 0.9): 1 of 4 pairs; gaps (0, 0) vs (0.5, 0): 1 + 1/2 of 2 pairs;
    # steps (200, 300) vs (never, 100): each mc run beats the one that never got there and loses to 100;
    # seconds (0.2, 0.4) vs (never, 1.0): mc's are smaller in every pair, and in every resample
    header = "| P(mc > X) [95% CI] | final eval return | final value gap | steps to optimal policy "
    assert header + "| seconds to optimal policy |" in lines
    assert "| a2c | 0.25 [0.00, 1.00] | 0.75 [0.50, 1.00] | 0.50 [0.00, 1.00] | 1.00 [1.00, 1.00] |" in lines
    assert (
        "The median run became optimal: mc between 150 and 250 steps (0.20 and 0.30 s); "
        "a2c between 0 and 100 steps (0.00 and 1.00 s)." in text
    )
    assert "*Bounded by the checkpoints* (every 100 env steps)" in text
    for meaning in ("- *IQM*:", "- *mean*:", "- *[95% CI]*:", "- *P(mc > X)*:", "- *Lower is better*", "- *Steps and"):
        assert sum(line.startswith(meaning) for line in lines) == 1
    assert "10,000 times within each env (stratified: one env, so one stratum)" in text
    assert "the others are left out, not censored at the budget" in text


def test_summary_of_other_algorithms_takes_the_first_as_reference():
    rows = [{**row, "algo": {"mc": "qrdqn", "a2c": "trpo"}[row["algo"]]} for row in HAND_MADE]
    text = summary_markdown(settings_of(["trpo", "qrdqn"]), rows, [], has_model=True)
    assert "| P(trpo > X) [95% CI] |" in text and "- *P(trpo > X)*:" in text
    # trpo is the a2c above: returns (0.7, 0.9) beat (0.8, 0.6) in 3 of 4 pairs; gaps 1/4; steps 1/2; seconds 0
    assert "| qrdqn | 0.75 [0.00, 1.00] | 0.25 [0.00, 0.50] | 0.50 [0.00, 1.00] | 0.00 [0.00, 0.00] |" in text
    no_model = summary_markdown(settings_of(["trpo", "qrdqn"]), rows, [], has_model=False)
    assert "| P(trpo > X) [95% CI] | final eval return |" in no_model
    assert "| qrdqn | 0.75 [0.00, 1.00] |" in no_model and "Bounded by the checkpoints" not in no_model


def test_summary_and_profiles_of_a_small_real_compare(tmp_path):
    out = tmp_path / "out"
    args = ["--env", ENV, "--algos", "mc", "mc-off-policy", "--seeds", "3", "--timesteps", "2000"]
    assert compare(out, *args, "--eval-every", "1000", "--eval-episodes", "5", "--workers", "1") == 0
    assert (out / "profiles.png").read_bytes()[:8] == PNG_SIGNATURE
    rows = read_rows(out / "runs.csv")
    summary = (out / "summary.md").read_text()

    def final(algo: str, column: str) -> list[float]:
        last = {}
        for row in rows:
            if row["algo"] == algo:
                last[row["seed"]] = row  # rows are sorted by seed and steps: the last one stays
        return [
            max(r["optimal_value"] - r["policy_value"], 0.0) if column == "gap" else r[column] for r in last.values()
        ]

    def shown(interval: st.Interval) -> str:
        return f"{interval.estimate:.4f} [{interval.low:.4f}, {interval.high:.4f}]".replace("-0.0000", "0.0000")

    for algo in ("mc", "mc-off-policy"):
        returns, gaps = final(algo, "eval_return_mean"), [g if g > 1e-9 else 0.0 for g in final(algo, "gap")]
        cells = [shown(st.iqm_interval([returns])), shown(st.mean_interval([returns]))]
        cells += [shown(st.iqm_interval([gaps])), shown(st.mean_interval([gaps]))]
        assert f"| {algo} | 3 | " + " | ".join(cells) + " |" in summary.splitlines()
    poi = st.improvement_interval([final("mc", "eval_return_mean")], [final("mc-off-policy", "eval_return_mean")])
    assert f"| mc-off-policy | {poi.estimate:.2f} [{poi.low:.2f}, {poi.high:.2f}] | " in summary
