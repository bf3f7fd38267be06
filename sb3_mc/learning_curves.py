"""Learning curves as a PNG: SB3's progress.csv (the logger's rows) or Monitor files, return and length against
timesteps or episodes (`sb3_mc.plots.save_learning_curves`)."""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from sb3_mc.png import PathLike
from sb3_mc.png import figure as _figure
from sb3_mc.png import save as _save

__all__ = ["save_learning_curves"]

_RETURN_COLUMNS = (("rollout/ep_rew_mean", "mean episode return"), ("eval/mean_reward", "evaluation return"))
_LENGTH_COLUMNS = (("rollout/ep_len_mean", "mean episode length"), ("eval/mean_ep_length", "evaluation length"))
_X_COLUMNS = (("time/total_timesteps", "timesteps"), ("time/episodes", "episodes"))


def _float(text: str | None) -> float:
    try:
        return float(text) if text not in (None, "") else np.nan
    except ValueError:
        return np.nan


def _read_csv(path: Path) -> tuple[dict[str, np.ndarray], dict[str, Any] | None]:
    """Columns of a CSV as float arrays, and the JSON header of a Monitor file (None otherwise)."""
    try:
        lines = path.read_text().splitlines()
    except (OSError, UnicodeDecodeError) as error:
        raise ValueError(f"cannot read {path}: {error}") from None
    header = None
    if lines and lines[0].startswith("#"):
        try:
            header = json.loads(lines[0][1:])
        except json.JSONDecodeError:
            header = {}
        lines = lines[1:]
    reader = csv.DictReader(lines)
    names = [name for name in (reader.fieldnames or []) if name]
    data: dict[str, list[float]] = {name: [] for name in names}
    for row in reader:
        for name in names:
            data[name].append(_float(row.get(name)))
    return {name: np.array(col, dtype=np.float64) for name, col in data.items()}, header


def _find_logs(source: Path) -> list[Path]:
    if source.is_file():
        return [source]
    if source.is_dir():
        progress = source / "progress.csv"
        if progress.is_file():
            return [progress]
        monitors = sorted(source.glob("*monitor.csv"))
        if monitors:
            return monitors
        raise ValueError(f"{source} holds neither a progress.csv nor a *monitor.csv file")
    monitor = source.with_name(f"{source.name}.monitor.csv")  # the `filename` given to Monitor(env, filename)
    if monitor.is_file():
        return [monitor]
    raise ValueError(f"no such file or folder: {source} (expected an SB3 progress.csv, a monitor.csv or their folder)")


def _rolling_mean(y: np.ndarray, window: int) -> np.ndarray:
    """Trailing mean over the last `window` points (fewer at the start)."""
    total = np.concatenate([[0.0], np.cumsum(y)])
    idx = np.arange(y.size)
    low = np.maximum(0, idx - window + 1)
    return (total[idx + 1] - total[low]) / (idx + 1 - low)


def _monitor_series(files: list[Path]) -> tuple[np.ndarray, np.ndarray]:
    """Episode returns and lengths of one or more Monitor files, in wall-clock order."""
    rewards, lengths, times = [], [], []
    for file in files:
        data, header = _read_csv(file)
        if "r" not in data or "l" not in data:
            raise ValueError(f"{file} is not a Monitor file: it has no 'r' and 'l' columns (found {sorted(data)})")
        start = float((header or {}).get("t_start", 0.0) or 0.0)
        rewards.append(data["r"])
        lengths.append(data["l"])
        times.append(start + data["t"] if "t" in data else np.arange(data["r"].size, dtype=np.float64))
    order = np.argsort(np.concatenate(times), kind="stable")
    return np.concatenate(rewards)[order], np.concatenate(lengths)[order]


def save_learning_curves(source: PathLike, path: PathLike, title: str | None = None) -> Path:
    """Episode return (and length, on a second panel) over training; returns the path of the PNG.

    `source` is an SB3 `progress.csv` (from `logger.configure(folder, ["csv"])`: `rollout/ep_rew_mean`,
    `rollout/ep_len_mean`, `eval/...` against `time/total_timesteps`), a Monitor CSV (`r`, `l`, `t`,
    per episode, drawn with a rolling mean), or a folder holding either. ValueError when nothing fits.
    """
    source = Path(os.fspath(source))
    files = _find_logs(source)
    data, header = _read_csv(files[0])
    monitor = header is not None or ("r" in data and "l" in data and not any(k.startswith("rollout/") for k in data))
    panels: list[tuple[str, list[tuple[np.ndarray, np.ndarray, str, bool]]]] = []
    if monitor:
        rewards, lengths = _monitor_series(files)
        if rewards.size == 0:
            raise ValueError(f"{files[0]} has no finished episodes yet")
        x = np.arange(1, rewards.size + 1, dtype=np.float64)
        window = int(min(100, max(1, rewards.size // 10)))
        xlabel = "episode"
        for y, name in ((rewards, "episode return"), (lengths, "episode length")):
            series = [(x, y, name, True)]
            if window > 1:
                series.append((x, _rolling_mean(y, window), f"mean of last {window}", False))
            panels.append((name, series))
    else:
        x_name, xlabel = next(((k, label) for k, label in _X_COLUMNS if k in data), (None, "log dump"))
        rows = len(next(iter(data.values()))) if data else 0
        x = data[x_name] if x_name else np.arange(1, rows + 1, dtype=np.float64)
        for name, columns in (("episode return", _RETURN_COLUMNS), ("episode length", _LENGTH_COLUMNS)):
            series = []
            for key, label in columns:
                if key in data:
                    keep = np.isfinite(data[key]) & np.isfinite(x)
                    if keep.any():
                        series.append((x[keep], data[key][keep], label, False))
            if series:
                panels.append((name, series))
        if not panels:
            known = [k for k, _ in _RETURN_COLUMNS + _LENGTH_COLUMNS]
            found = sorted(data) if data else "no columns"
            raise ValueError(
                f"{files[0]} has no learning-curve data: expected SB3 progress columns {known} (with values) or "
                f"Monitor columns r, l, t; found {found}"
            )

    fig = _figure(7.0, 2.6 * len(panels) + 0.6)
    axes = fig.subplots(len(panels), 1, sharex=True, squeeze=False)[:, 0]
    for ax, (name, series) in zip(axes, panels, strict=True):
        for xs, ys, label, raw in series:
            if raw:
                ax.plot(xs, ys, color="0.65", linewidth=0.6, alpha=0.8, label=label)
            else:
                ax.plot(xs, ys, linewidth=1.6, marker="." if xs.size < 60 else None, label=label)
        ax.set_ylabel(name)
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    axes[-1].set_xlabel(xlabel)
    fig.suptitle(title or f"learning curves ({files[0].name})")
    return _save(fig, path)
