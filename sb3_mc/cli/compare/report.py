"""The outputs of a comparison: `runs.csv` (tidy rows), `curves.png`, `profiles.png` and `summary.md`."""

from __future__ import annotations

import csv
import json
import math
import os
import statistics
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from sb3_mc.cli.compare import statistics as seed_stats
from sb3_mc.cli.compare.runs import COLUMNS, RunResult
from sb3_mc.common.atomic import atomic_path, open_atomic, write_text

__all__ = [
    "PROFILES_FILE",
    "SETTINGS_FILE",
    "CsvWriter",
    "Settings",
    "algo_stats",
    "load_rows",
    "read_rows",
    "read_settings",
    "save_curves",
    "save_profiles",
    "settings_differences",
    "settings_record",
    "summary_markdown",
    "value_gap",
    "write_settings",
]

OPTIMAL_TOL = 1e-9  # a value gap below this counts as zero
_INT_COLUMNS = {"seed", "timesteps"}
_STR_COLUMNS = {"algo"}
SETTINGS_FILE = "settings.json"  # what runs.csv was made with, for --resume
PROFILES_FILE = "profiles.png"  # written beside curves.png
SETTINGS_FORMAT = 1
_COMPARED = ("env_id", "env_kwargs", "timesteps", "eval_every", "eval_episodes", "gamma")


# ------------------------------------------------------------------------------------------- CSV
def _format(value: Any) -> str:
    if isinstance(value, (bool, np.bool_)):
        return str(bool(value))
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        value = float(value)
        return "" if math.isnan(value) else repr(value)
    return str(value)


def _parse(column: str, text: str) -> Any:
    if column in _STR_COLUMNS:
        return text
    if column in _INT_COLUMNS:
        return int(text)
    return float(text) if text != "" else float("nan")


class CsvWriter:
    """The rows of a comparison in `runs.csv`, sorted by (algorithm, seed, timesteps).

    The whole file is rewritten through `atomic_path` after each finished run (`add`), so an interrupted
    comparison keeps what finished and a reader never sees half a file. Nothing is written before the first
    `add` or `finalize`: an earlier runs.csv stays as it was until there is something new to put there.
    `rows` are the rows it starts with (the runs a resumed comparison keeps).
    """

    def __init__(self, path: str | os.PathLike, algo_order: Sequence[str], rows: Iterable[dict[str, Any]] = ()) -> None:
        self.path = Path(path)
        self.algo_order = list(algo_order)
        self.rows: list[dict[str, Any]] = list(rows)
        self.added = 0  # rows added by `add` (not the ones it started with)

    def write(self) -> None:
        """Replace runs.csv with the header and every row, sorted."""
        self.rows.sort(key=self.sort_key)
        with open_atomic(self.path, "w", newline="") as file:
            writer = csv.writer(file)
            writer.writerow(COLUMNS)
            for row in self.rows:
                writer.writerow([_format(row[column]) for column in COLUMNS])

    def add(self, rows: Sequence[dict[str, Any]]) -> None:
        self.rows.extend(rows)
        self.added += len(rows)
        self.write()

    def sort_key(self, row: dict[str, Any]) -> tuple:
        algo = row["algo"]
        rank = self.algo_order.index(algo) if algo in self.algo_order else len(self.algo_order)
        return rank, algo, row["seed"], row["timesteps"]

    def finalize(self) -> None:
        self.write()


def read_rows(path: str | os.PathLike) -> list[dict[str, Any]]:
    """The rows of a `runs.csv`, typed (empty cells are NaN)."""
    with Path(path).open(newline="") as file:
        return [{column: _parse(column, row[column]) for column in COLUMNS} for row in csv.DictReader(file)]


def load_rows(path: str | os.PathLike) -> list[dict[str, Any]]:
    """The rows of a `runs.csv` written by compare, checked: its header, an algorithm, a seed and a step count
    in every row, numbers in the other cells. ValueError (saying which line) for anything else."""
    try:
        with Path(path).open(newline="", encoding="utf-8") as file:
            reader = csv.reader(file)
            header = next(reader, None)
            if header is None or tuple(header) != COLUMNS:
                raise ValueError(f"its header is not {','.join(COLUMNS)}")
            return [_checked_row(cells, reader.line_num) for cells in reader if cells]
    except (csv.Error, UnicodeDecodeError) as error:
        raise ValueError(f"it is not a UTF-8 CSV file ({error})") from None


def _checked_row(cells: list[str], line: int) -> dict[str, Any]:
    if len(cells) != len(COLUMNS):
        raise ValueError(f"line {line} has {len(cells)} cells, not {len(COLUMNS)}")
    try:
        row = {column: _parse(column, text) for column, text in zip(COLUMNS, cells, strict=True)}
    except ValueError:
        raise ValueError(f"line {line} has a cell that is not a number: {','.join(cells)}") from None
    if not row["algo"] or row["seed"] < 0 or row["timesteps"] < 0:
        raise ValueError(f"line {line} has no algorithm, or a negative seed or step count: {','.join(cells)}")
    return row


# ------------------------------------------------------------------------------------- settings.json
def settings_record(settings: Settings) -> dict[str, Any]:
    """What settings.json keeps of a comparison: what its rows depend on, and the algorithms and seeds it covers.

    As JSON sees it (tuples become lists), so that a record read back compares equal to a fresh one.
    """
    record = {
        "format": SETTINGS_FORMAT,
        "env_id": settings.env_id,
        "env_kwargs": settings.env_kwargs or {},
        "timesteps": settings.timesteps,
        "eval_every": settings.eval_every,
        "eval_episodes": settings.eval_episodes,
        "gamma": float(settings.config["gamma"]),
        "config": {algo: settings.config[algo] for algo in settings.algos},
        "algos": list(settings.algos),
        "seeds": list(settings.seeds),
    }
    return json.loads(json.dumps(record, default=str))


def write_settings(path: str | os.PathLike, record: dict[str, Any]) -> Path:
    """settings.json, atomically."""
    return write_text(path, json.dumps(record, indent=2, sort_keys=True) + "\n")


def read_settings(path: str | os.PathLike) -> dict[str, Any]:
    """A settings.json written by compare; ValueError when it is not one (OSError when it cannot be read)."""
    try:
        record = json.loads(Path(path).read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise ValueError(f"it is not a JSON file ({error})") from None
    _check_record(record)
    return record


def _check_record(record: Any) -> None:
    """The keys and types `settings_record` writes (ValueError naming the first that is wrong)."""
    if not isinstance(record, dict) or record.get("format") != SETTINGS_FORMAT:
        raise ValueError(f"it is not a settings file of sb3-mc compare (format {SETTINGS_FORMAT})")
    kinds: dict[str, type | tuple[type, ...]] = {
        "env_id": str,
        "env_kwargs": dict,
        "timesteps": int,
        "eval_every": int,
        "eval_episodes": int,
    }
    kinds |= {"gamma": (int, float), "config": dict, "algos": list, "seeds": list}
    for key, kind in kinds.items():
        if not isinstance(record.get(key), kind) or isinstance(record.get(key), bool):
            raise ValueError(f"its {key!r} is missing or not a {getattr(kind, '__name__', 'number')}")
    algos, config = record["algos"], record["config"]
    if not all(isinstance(algo, str) for algo in algos) or sorted(config) != sorted(algos):
        raise ValueError("its 'config' does not have one section per algorithm of 'algos'")
    if not all(isinstance(section, dict) for section in config.values()):
        raise ValueError("its 'config' sections are not mappings")
    if not all(isinstance(seed, int) and not isinstance(seed, bool) and seed >= 0 for seed in record["seeds"]):
        raise ValueError("its 'seeds' are not non-negative integers")


def settings_differences(old: dict[str, Any], new: dict[str, Any]) -> list[str]:
    """What differs between two records in what the rows depend on ("timesteps 200, now 400"); [] if nothing.

    The env, the budget, the evaluation, gamma, and the config of every algorithm both have; algorithms and
    seeds may differ (a resumed comparison adds runs).
    """
    differences = [
        f"{key} {_json(old[key])}, now {_json(new[key])}" for key in _COMPARED if old.get(key) != new.get(key)
    ]
    for algo in (a for a in new["config"] if a in old["config"]):
        before, after = old["config"][algo], new["config"][algo]
        for key in sorted(set(before) | set(after)):
            if before.get(key) != after.get(key):
                differences.append(f"config {algo}.{key} {_json(before.get(key))}, now {_json(after.get(key))}")
    return differences


def _json(value: Any) -> str:
    return "unset" if value is None else json.dumps(value)


# ------------------------------------------------------------------------------------------ stats
def value_gap(row: dict[str, Any]) -> float:
    """optimal_value - policy_value (NaN without a model; inf for a policy whose value is -inf)."""
    return float(row["optimal_value"]) - float(row["policy_value"])


def _runs(rows: Iterable[dict[str, Any]], algo: str) -> dict[int, list[dict[str, Any]]]:
    runs: dict[int, list[dict[str, Any]]] = {}
    for row in rows:
        if row["algo"] == algo:
            runs.setdefault(int(row["seed"]), []).append(row)
    for run in runs.values():
        run.sort(key=lambda r: r["timesteps"])
    return runs


@dataclass
class AlgoStats:
    """What the summary says about one algorithm (medians over the seeds that got there), and each run's figures.

    Per run, in seed order: the first checkpoint where the policy was optimal (`optimal_steps`, inf if it never
    was) and the checkpoint before it (`before_optimal_steps`, 0 for the first), the same in training seconds.
    """

    algo: str
    runs: int
    reached: int = 0
    steps_to_optimal: float = float("nan")
    seconds_to_optimal: float = float("nan")
    zero_gap: int = 0
    steps_to_zero_gap: float = float("nan")
    final_gaps: list[float] = field(default_factory=list)
    final_fractions: list[float] = field(default_factory=list)
    final_returns: list[float] = field(default_factory=list)
    seconds: list[float] = field(default_factory=list)
    optimal_steps: list[float] = field(default_factory=list)
    before_optimal_steps: list[float] = field(default_factory=list)
    optimal_seconds: list[float] = field(default_factory=list)
    before_optimal_seconds: list[float] = field(default_factory=list)


def _is_optimal(row: dict[str, Any]) -> bool:
    return bool(row["optimal_action_fraction"] >= 1.0 - 1e-12)


def algo_stats(rows: Sequence[dict[str, Any]], algo: str) -> AlgoStats:
    runs = _runs(rows, algo)
    stats = AlgoStats(algo, runs=len(runs))
    steps, seconds, zero_steps = [], [], []
    for seed in sorted(runs):
        run = runs[seed]
        index = next((i for i, r in enumerate(run) if _is_optimal(r)), None)
        if index is not None:
            first, before = run[index], (run[index - 1] if index > 0 else None)
            steps.append(first["timesteps"])
            seconds.append(first["wall_time_s"])
            stats.optimal_steps.append(float(first["timesteps"]))
            stats.optimal_seconds.append(float(first["wall_time_s"]))
            stats.before_optimal_steps.append(float(before["timesteps"]) if before else 0.0)
            stats.before_optimal_seconds.append(float(before["wall_time_s"]) if before else 0.0)
        else:
            stats.optimal_steps.append(math.inf)
            stats.optimal_seconds.append(math.inf)
            stats.before_optimal_steps.append(math.inf)
            stats.before_optimal_seconds.append(math.inf)
        zero = next((r for r in run if value_gap(r) <= OPTIMAL_TOL), None)
        if zero is not None:
            zero_steps.append(zero["timesteps"])
        last = run[-1]
        stats.final_gaps.append(value_gap(last))
        stats.final_fractions.append(float(last["optimal_action_fraction"]))
        stats.final_returns.append(float(last["eval_return_mean"]))
        stats.seconds.append(float(last["wall_time_s"]))
    stats.reached, stats.zero_gap = len(steps), len(zero_steps)
    if steps:
        stats.steps_to_optimal = statistics.median(steps)
        stats.seconds_to_optimal = statistics.median(seconds)
    if zero_steps:
        stats.steps_to_zero_gap = statistics.median(zero_steps)
    return stats


# ------------------------------------------------------------------------------------------ curves
def _curve_arrays(
    runs: dict[int, list[dict[str, Any]]], metric: Callable[[dict[str, Any]], float]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(mean timesteps, mean wall time, metric matrix seeds x checkpoints), aligned by checkpoint index."""
    length = min(len(run) for run in runs.values())
    ordered = [runs[seed][:length] for seed in sorted(runs)]
    steps = np.array([[r["timesteps"] for r in run] for run in ordered], dtype=float).mean(axis=0)
    wall = np.array([[r["wall_time_s"] for r in run] for run in ordered], dtype=float).mean(axis=0)
    values = np.array([[metric(r) for r in run] for run in ordered], dtype=float)
    values[~np.isfinite(values)] = np.nan
    return steps, wall, values


def _style(index: int) -> dict[str, Any]:
    """The colour and line style of the index-th algorithm: matplotlib's ten colours, then dashed, dotted, ..."""
    return {"color": f"C{index % 10}", "linestyle": ("-", "--", ":", "-.")[index // 10 % 4]}


def _band(axis: Any, x: np.ndarray, values: np.ndarray, style: dict[str, Any], label: str) -> None:
    """IQM over seeds (rows of `values`) as a line, its 95% bootstrap interval as a band."""
    line, low, high = seed_stats.curve_bands(values)
    axis.plot(x, line, marker="o", markersize=3, linewidth=1.6, label=label, **style)
    if values.shape[0] > 1:
        axis.fill_between(x, low, high, color=style["color"], alpha=0.2, linewidth=0)


# the figures' margins, fixed: matplotlib's constrained layout measured every label and took a third of the time
# of drawing the two pictures (0.66 s -> 0.46 s for a small comparison)
MARGINS = {"left": 0.05, "right": 0.99, "bottom": 0.11, "top": 0.9, "wspace": 0.22}


def save_curves(
    rows: Sequence[dict[str, Any]], algos: Sequence[str], path: str | os.PathLike, title: str, has_model: bool
) -> Path:
    """Value gap to the optimum (or the eval return, for envs without a model) against env steps and against
    wall time (log scale), and for envs with a model the optimal-action share against env steps: the IQM over
    seeds as a line, its 95% bootstrap interval (seeds resampled) as a band, one colour per algorithm.

    Also writes `profiles.png` beside it (`save_profiles`).
    """
    from matplotlib.figure import Figure

    def clipped_gap(row: dict[str, Any]) -> float:
        return max(value_gap(row), 0.0)  # -1e-16 is a rounding error, not a better-than-optimal policy

    metric = clipped_gap if has_model else (lambda r: float(r["eval_return_mean"]))
    ylabel = "value gap  V*(start) - V(start)  (symlog)" if has_model else "eval return (mean over the episodes)"
    panels = 3 if has_model else 2
    figure = Figure(figsize=(6 * panels, 4.8))
    figure.subplots_adjust(**MARGINS)
    axes = figure.subplots(1, panels)
    axes[1].sharey(axes[0])
    walls: list[np.ndarray] = []
    highest = 0.0
    for index, algo in enumerate(algos):
        runs = _runs(rows, algo)
        if not runs:
            continue
        style = _style(index)
        label = f"{algo} ({len(runs)} seed{'s' if len(runs) != 1 else ''})"
        steps, wall, values = _curve_arrays(runs, metric)
        walls.append(wall)
        if values.size and np.isfinite(values).any():
            highest = max(highest, float(np.nanmax(values)))
        _band(axes[0], steps, values, style, label)
        _band(axes[1], wall, values, style, label)
        if has_model:
            _, _, fractions = _curve_arrays(runs, lambda r: float(r["optimal_action_fraction"]))
            _band(axes[2], steps, fractions, style, label)
    axes[0].set_xlabel("env steps")
    axes[0].set_ylabel(ylabel)
    axes[1].set_xlabel("training wall time (s, log scale; checkpoint evaluation excluded)")
    if walls and all(np.all(w > 0) for w in walls):
        axes[1].set_xscale("log")
    if has_model:
        for axis in axes[:2]:
            axis.set_yscale("symlog", linthresh=1e-3)
            axis.set_ylim(0.0, max(2.0 * highest, 1e-2))
            axis.axhline(0.0, color="black", linewidth=0.8)
        axes[2].set_xlabel("env steps")
        axes[2].set_ylabel("share of states taking an optimal action")
        axes[2].set_ylim(-0.03, 1.03)
    for axis in axes:
        axis.grid(True, alpha=0.3)
    axes[0].legend(loc="best")
    figure.suptitle(f"{title}  (line: IQM over seeds, band: its 95% bootstrap interval)")
    path = Path(path)
    with atomic_path(path) as temporary:  # a failed or interrupted save leaves the previous picture whole
        figure.savefig(temporary, dpi=110, format="png")
    save_profiles(rows, algos, path.with_name(PROFILES_FILE), title, has_model)
    return path


def _final_gap(gap: float) -> float:
    """A final value gap for the statistics: one below OPTIMAL_TOL (or a -1e-16 rounding error) is 0."""
    return 0.0 if gap <= OPTIMAL_TOL else gap


def _grid(values: Sequence[np.ndarray], low: float | None = None, high: float | None = None) -> np.ndarray:
    """Thresholds for a profile: 201 evenly spaced over the finite values' range with a margin (or from `low`
    to `high` where given), and the values themselves, where the profile steps."""
    finite = np.concatenate([v[np.isfinite(v)] for v in values]) if values else np.array([])
    start = low if low is not None else (float(finite.min()) if finite.size else 0.0)
    stop = high if high is not None else (float(finite.max()) if finite.size else 1.0)
    margin = 0.05 * (stop - start) if stop > start else 0.05 * max(abs(start), 1.0)
    start -= margin if low is None else 0.0
    stop += margin if high is None else 0.0
    return np.unique(np.concatenate([np.linspace(start, stop, 201), finite]))


def save_profiles(
    rows: Sequence[dict[str, Any]], algos: Sequence[str], path: str | os.PathLike, title: str, has_model: bool
) -> Path:
    """profiles.png: performance profiles of the runs' final figures, one line per algorithm with its 95%
    bootstrap band: the share of runs whose final eval return is above tau, and for envs with a model the
    share whose final value gap is at most tau and the share that have reached the optimal policy by tau steps.
    """
    from matplotlib.figure import Figure

    every = [(index, algo_stats(rows, algo)) for index, algo in enumerate(algos)]
    every = [(index, stats) for index, stats in every if stats.runs]
    panels: list[tuple[str, str, bool, Callable[[AlgoStats], list[float]], dict[str, Any]]] = [
        ("final eval return  tau", "share of runs with final return > tau", True, lambda s: s.final_returns, {})
    ]
    if has_model:
        budget = max((float(row["timesteps"]) for row in rows), default=1.0)
        panels += [
            ("final value gap  tau  (symlog)", "share of runs with final value gap <= tau", False,
             lambda s: [_final_gap(g) for g in s.final_gaps], {"low": 0.0}),
            ("env steps  tau", "share of runs with the optimal policy by tau steps", False,
             lambda s: s.optimal_steps, {"low": 0.0, "high": budget}),
        ]  # fmt: skip
    figure = Figure(figsize=(6 * len(panels), 4.8))
    figure.subplots_adjust(**MARGINS)
    axes = np.atleast_1d(figure.subplots(1, len(panels)))
    for axis, (xlabel, ylabel, higher, scores_of, limits) in zip(axes, panels, strict=True):
        scores = {index: np.asarray(scores_of(stats), dtype=float) for index, stats in every}
        taus = _grid(list(scores.values()), **limits)
        for index, stats in every:
            style = _style(index)
            if np.isnan(scores[index]).all():
                continue
            profile, low, high = seed_stats.profile_bands([scores[index]], taus, higher_is_better=higher)
            label = f"{stats.algo} ({stats.runs} run{'s' if stats.runs != 1 else ''})"
            axis.plot(taus, profile, drawstyle="steps-post", linewidth=1.6, label=label, **style)
            if stats.runs > 1:
                axis.fill_between(taus, low, high, step="post", color=style["color"], alpha=0.2, linewidth=0)
        axis.set_xlabel(xlabel)
        axis.set_ylabel(ylabel)
        axis.set_ylim(-0.03, 1.03)
        axis.grid(True, alpha=0.3)
    if has_model:
        axes[1].set_xscale("symlog", linthresh=1e-3)
        axes[1].set_xlim(left=0.0)
    axes[0].legend(loc="best")
    figure.suptitle(f"{title}  performance profiles (band: 95% bootstrap interval, runs resampled)")
    path = Path(path)
    with atomic_path(path) as temporary:
        figure.savefig(temporary, dpi=110, format="png")
    return path


# ----------------------------------------------------------------------------------------- summary
@dataclass
class Settings:
    """The comparison's settings, for the summary."""

    env_id: str
    env_kwargs: dict[str, Any]
    algos: list[str]
    seeds: list[int]
    timesteps: int
    eval_every: int
    eval_episodes: int
    backend: str
    workers: int | None
    config: dict[str, Any]
    config_file: str | None = None
    optimal_value: float | None = None
    gym_packages: list[str] = field(default_factory=list)


def _num(value: float, digits: int = 4) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "n/a"
    if isinstance(value, float) and math.isinf(value):
        return "inf" if value > 0 else "-inf"
    if abs(value) < OPTIMAL_TOL:
        value = 0.0  # no "-0.0000" for a gap of -1e-16
    return f"{value:.{digits}f}"


def _count(value: float) -> str:
    return "n/a" if math.isnan(value) else f"{value:,.0f}"


def _spread(values: list[float], digits: int = 4) -> str:
    finite = [v for v in values if not math.isnan(v)]
    if not finite:
        return "n/a"
    with np.errstate(all="ignore"):
        mean = float(np.mean(finite))  # inf if a run ended with an infinitely bad policy (gamma = 1)
    if len(finite) == 1:
        return _num(mean, digits)
    return f"{_num(mean, digits)} [{_num(min(finite), digits)}, {_num(max(finite), digits)}]"


def _mean_sd(values: list[float]) -> str:
    finite = [v for v in values if not math.isnan(v)]
    if not finite:
        return "n/a"
    if len(finite) == 1:
        return _num(finite[0])
    return f"{_num(statistics.fmean(finite))} ± {_num(statistics.stdev(finite))}"


def _interval(values: Sequence[float], statistic: str, digits: Callable[[float], str]) -> str:
    """The IQM (or the mean) of the values that are not NaN as "x [low, high]"; "n/a" without any."""
    finite = [v for v in values if not math.isnan(v)]
    if not finite:
        return "n/a"
    get = seed_stats.iqm_interval if statistic == "iqm" else seed_stats.mean_interval
    interval = get([finite])
    return f"{digits(interval.estimate)} [{digits(interval.low)}, {digits(interval.high)}]"


def _improvement(x: Sequence[float], y: Sequence[float], higher_is_better: bool) -> str:
    """P(X > Y) as "p [low, high]"; "n/a" if either has no value."""
    a, b = [v for v in x if not math.isnan(v)], [v for v in y if not math.isnan(v)]
    if not a or not b:
        return "n/a"
    interval = seed_stats.improvement_interval([a], [b], higher_is_better=higher_is_better)
    return f"{interval.estimate:.2f} [{interval.low:.2f}, {interval.high:.2f}]"


def _reached(values: Sequence[float]) -> list[float]:
    return [v for v in values if math.isfinite(v)]


def _between(lower: Sequence[float], upper: Sequence[float], digits: Callable[[float], str]) -> str:
    """The IQM of the checkpoints before the first optimal ones and of those, as "a - b" (IQM is monotone)."""
    if not _reached(upper):
        return "n/a"
    return f"{digits(seed_stats.iqm(_reached(lower)))} - {digits(seed_stats.iqm(_reached(upper)))}"


def _checkpoint_bounds(settings: Settings, every: list[AlgoStats]) -> list[str]:
    """The paragraph that says how the checkpoint spacing bounds the steps and seconds to the optimal policy."""
    parts = []
    for stats in every:
        if not stats.reached:
            continue
        low_steps = statistics.median(_reached(stats.before_optimal_steps))
        low_seconds = statistics.median(_reached(stats.before_optimal_seconds))
        parts.append(
            f"{stats.algo} between {_count(low_steps)} and {_count(stats.steps_to_optimal)} steps "
            f"({_num(low_seconds, 2)} and {_num(stats.seconds_to_optimal, 2)} s)"
        )
    if not parts:
        return []
    return [
        f"*Bounded by the checkpoints* (every {settings.eval_every:,} env steps): a run is seen optimal only at "
        "a checkpoint, so its steps and seconds to the optimal policy are those of its first optimal checkpoint, "
        "and it became optimal after the checkpoint before. The median run became optimal: " + "; ".join(parts) + ".",
        "",
    ]


def _over_seeds(settings: Settings, every: list[AlgoStats], has_model: bool) -> list[str]:
    """The section of summary.md with the IQM, the mean and the probability of improvement, and what they mean."""
    finished = [stats for stats in every if stats.runs]
    if not finished:
        return []
    ret = partial(_num, digits=4)
    secs = partial(_num, digits=2)  # mc gets there in tenths of a second
    lines = ["## Over the seeds: IQM, mean and 95% bootstrap intervals", ""]
    if has_model:
        lines += [
            "| algo | runs | final eval return, IQM [95% CI] | final eval return, mean [95% CI] "
            "| final value gap, IQM [95% CI] | final value gap, mean [95% CI] |",
            "|---|---|---|---|---|---|",
        ]
        for stats in finished:
            gaps = [_final_gap(g) for g in stats.final_gaps]
            lines.append(
                f"| {stats.algo} | {stats.runs} | {_interval(stats.final_returns, 'iqm', ret)} "
                f"| {_interval(stats.final_returns, 'mean', ret)} | {_interval(gaps, 'iqm', ret)} "
                f"| {_interval(gaps, 'mean', ret)} |"
            )
        lines += [
            "",
            "| algo | optimal policy reached | steps to it, IQM [95% CI] | steps to it, mean [95% CI] "
            "| seconds to it, IQM [95% CI] | seconds to it, mean [95% CI] | IQM between checkpoints: steps; seconds |",
            "|---|---|---|---|---|---|---|",
        ]
        for stats in finished:
            steps, seconds = _reached(stats.optimal_steps), _reached(stats.optimal_seconds)
            bound = (
                f"{_between(stats.before_optimal_steps, stats.optimal_steps, _count)}; "
                f"{_between(stats.before_optimal_seconds, stats.optimal_seconds, secs)}"
            )
            lines.append(
                f"| {stats.algo} | {stats.reached}/{stats.runs} | {_interval(steps, 'iqm', _count)} "
                f"| {_interval(steps, 'mean', _count)} | {_interval(seconds, 'iqm', secs)} "
                f"| {_interval(seconds, 'mean', secs)} | {bound if steps else 'n/a'} |"
            )
    else:
        lines += ["| algo | runs | final eval return, IQM [95% CI] | final eval return, mean [95% CI] |"]
        lines += ["|---|---|---|---|"]
        for stats in finished:
            lines.append(
                f"| {stats.algo} | {stats.runs} | {_interval(stats.final_returns, 'iqm', ret)} "
                f"| {_interval(stats.final_returns, 'mean', ret)} |"
            )
    lines.append("")
    lines += _improvements(settings, every, has_model)
    lines += _meanings(settings, has_model, _reference(settings.algos))
    return lines


def _reference(algos: Sequence[str]) -> str:
    """The algorithm the probability of improvement is of: mc if it is compared, else the first one."""
    return "mc" if "mc" in algos else algos[0]


def _improvements(settings: Settings, every: list[AlgoStats], has_model: bool) -> list[str]:
    """The table of P(reference > X) for every other algorithm that finished a run."""
    reference = _reference(settings.algos)
    mine = next(stats for stats in every if stats.algo == reference)
    others = [stats for stats in every if stats.algo != reference and stats.runs]
    if not others:
        return []
    if not mine.runs:
        return [f"No probability of improvement: {reference} has no finished run.", ""]
    columns = ["final eval return"]
    if has_model:
        columns += ["final value gap", "steps to optimal policy", "seconds to optimal policy"]
    lines = [
        f"| P({reference} > X) [95% CI] | " + " | ".join(columns) + " |",
        "|---|" + "---|" * len(columns),
    ]
    for other in others:
        cells = [_improvement(mine.final_returns, other.final_returns, True)]
        if has_model:
            gaps, other_gaps = [_final_gap(g) for g in mine.final_gaps], [_final_gap(g) for g in other.final_gaps]
            cells += [
                _improvement(gaps, other_gaps, False),
                _improvement(mine.optimal_steps, other.optimal_steps, False),
                _improvement(mine.optimal_seconds, other.optimal_seconds, False),
            ]
        lines.append(f"| {other.algo} | " + " | ".join(cells) + " |")
    return [*lines, ""]


def _meanings(settings: Settings, has_model: bool, reference: str) -> list[str]:
    """One line per statistic of the section: what it is."""
    lines = [
        "- *IQM*: the interquartile mean, the mean of the runs' values once the lowest and the highest quarter "
        "(int(n / 4) runs each) are dropped, as rliable computes it: unlike the mean, one odd seed barely moves it.",
        "- *mean*: the average over the runs.",
        f"- *[95% CI]*: the percentile bootstrap interval, runs resampled with replacement "
        f"{seed_stats.N_RESAMPLES:,} times within each env (stratified: one env, so one stratum) by a generator "
        "seeded 0, so the same rows give the same interval; over a handful of seeds it is too narrow rather than "
        "too wide.",
        f"- *P({reference} > X)*: the probability of improvement, the chance that a random run of {reference} does "
        "better than a random run of X (Mann-Whitney U / (n m), ties count 1/2): 0.5 is no difference, 1 means "
        f"every run of {reference} beats every run of X; its interval resamples both algorithms' runs.",
    ]
    if has_model:
        lines += [
            "- *Lower is better* for the value gap and the steps and seconds to the optimal policy: there P("
            f"{reference} > X) is the chance that {reference}'s figure is the smaller one.",
            "- *Steps and seconds to the optimal policy*: the IQM and the mean are over the runs that reached it "
            "(counted in 'optimal policy reached'; the others are left out, not censored at the budget); in the "
            "probability of improvement a run that never reached it does worse than any that did, and ties with "
            "another that never did.",
            f"- *IQM between checkpoints*: runs are scored every {settings.eval_every:,} env steps, so a run's "
            "figure is that of its first optimal checkpoint, an upper bound; the IQM of the checkpoints just "
            "before is the lower bound.",
            "- *Final value gap*: below 1e-9 counts as 0 (runs that end optimal tie).",
        ]
    return [*lines, ""]


def _yaml(config: dict[str, Any]) -> str:
    try:
        import yaml

        return yaml.safe_dump(config, sort_keys=False, default_flow_style=False).rstrip()
    except ImportError:  # pragma: no cover - pyyaml is a dependency
        import json

        return json.dumps(config, indent=2)


def summary_markdown(
    settings: Settings,
    rows: Sequence[dict[str, Any]],
    failures: Sequence[RunResult],
    has_model: bool,
    notes: Sequence[str] = (),
) -> str:
    """summary.md: per algorithm, steps and seconds to the optimal policy, final gap and return; settings; errors."""
    n_seeds = len(settings.seeds)
    lines = [f"# sb3-mc compare: {settings.env_id}", ""]
    if has_model:
        header = (
            "| algo | runs finished | optimal policy reached | steps to optimal policy (median) "
            "| seconds to optimal policy (median) | zero value gap reached | steps to zero gap (median) "
            "| final value gap, mean [min, max] | final optimal-action share | final eval return, mean ± sd "
            "| training seconds (median) |"
        )
        lines += [header, "|" + "---|" * header.count(" | ") + "---|"]
    else:
        header = "| algo | runs finished | final eval return, mean ± sd over seeds | training seconds (median) |"
        lines += [header, "|---|---|---|---|"]
    every = [algo_stats(rows, algo) for algo in settings.algos]
    for stats in every:
        algo = stats.algo
        seconds = _num(statistics.median(stats.seconds), 1) if stats.seconds else "n/a"
        if has_model:
            lines.append(
                f"| {algo} | {stats.runs}/{n_seeds} | {stats.reached}/{n_seeds} | {_count(stats.steps_to_optimal)} "
                f"| {_num(stats.seconds_to_optimal, 1)} | {stats.zero_gap}/{n_seeds} "
                f"| {_count(stats.steps_to_zero_gap)} | {_spread(stats.final_gaps)} "
                f"| {_spread(stats.final_fractions, 3)} | {_mean_sd(stats.final_returns)} | {seconds} |"
            )
        else:
            lines.append(f"| {algo} | {stats.runs}/{n_seeds} | {_mean_sd(stats.final_returns)} | {seconds} |")
    lines.append("")
    if has_model:
        lines += [
            "*Optimal policy*: the first checkpoint where every reachable non-terminal state takes an optimal "
            "action (ties within 1e-9 of max Q*). *Zero value gap*: the first checkpoint where the greedy policy's "
            "exact value from the start equals the optimum (it may still differ in states it never visits). "
            "Medians are over the seeds that got there. Final values are at the last checkpoint; seconds are "
            "training time without checkpoint evaluation.",
            "",
            *_checkpoint_bounds(settings, every),
        ]
    else:
        lines += [
            "This env has no model (`unwrapped.P`), so there is no exact optimum: the comparison is the deterministic "
            "greedy policy's mean return over the evaluation episodes.",
            "",
        ]
    lines += _over_seeds(settings, every, has_model)
    lines += ["## Settings", ""]
    kwargs = settings.env_kwargs or {}
    lines.append(f"- env: `{settings.env_id}`" + (f", kwargs `{kwargs}`" if kwargs else ""))
    if settings.gym_packages:
        lines.append(f"- gym packages: {', '.join(f'`{package}`' for package in settings.gym_packages)}")
    lines.append(f"- algorithms: {', '.join(settings.algos)}")
    lines.append(f"- seeds: {', '.join(str(s) for s in settings.seeds)} ({n_seeds} per algorithm)")
    lines.append(f"- timesteps per run: {settings.timesteps:,}; checkpoint every {settings.eval_every:,} env steps")
    lines.append(
        f"- evaluation: {settings.eval_episodes} deterministic episodes per checkpoint on a plain env "
        "seeded with seed + 1000"
    )
    if settings.optimal_value is not None and not math.isnan(settings.optimal_value):
        lines.append(f"- optimal value from the start (dynamic programming): {settings.optimal_value:.6f}")
    workers = "" if settings.workers is None else f", {settings.workers} worker{'s' if settings.workers != 1 else ''}"
    lines.append(f"- backend: {settings.backend}{workers}")
    source = f" (defaults updated from `{settings.config_file}`)" if settings.config_file else " (defaults)"
    lines += ["", f"Config{source}:", "", "```yaml", _yaml(settings.config), "```", ""]
    for note in notes:
        lines += [note, ""]
    if failures:
        lines += ["## Errors", ""]
        for failure in sorted(failures, key=lambda f: (settings.algos.index(f.algo), f.seed)):
            lines.append(f"- {failure.algo} seed {failure.seed}: {failure.error}")
        lines.append("")
    return "\n".join(lines)
