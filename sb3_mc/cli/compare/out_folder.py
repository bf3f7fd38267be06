"""The --out folder of `sb3-mc compare`: what an earlier comparison left there (kept by --resume), and runs.csv
and settings.json written as runs finish."""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path
from typing import Any

from sb3_mc.cli.compare import report
from sb3_mc.cli.shared import CliError, error_text
from sb3_mc.common.interrupts import shielded

__all__ = ["Earlier", "Outputs", "earlier_runs", "entries", "not_empty_message", "out_mode"]


def out_mode(args: argparse.Namespace) -> str:
    """ "fresh", "overwrite" or "resume": what to do with an --out that holds files."""
    overwrite, resume = getattr(args, "overwrite", False), getattr(args, "resume", False)
    if overwrite and resume:
        raise CliError("--overwrite and --resume exclude each other: one starts afresh, the other keeps the runs")
    return "overwrite" if overwrite else "resume" if resume else "fresh"


def entries(out: Path, given: str) -> list[str]:
    """The names in --out (none if it does not exist yet)."""
    if not out.is_dir():
        return []
    try:
        return sorted(entry.name for entry in out.iterdir())
    except OSError as error:
        raise CliError(f"--out {given}: {error_text(error)}") from None


def not_empty_message(given: str, names: list[str]) -> str:
    shown = ", ".join(names[:4]) + (f" and {len(names) - 4} more" if len(names) > 4 else "")
    return (
        f"--out {given} already holds {shown}: add --resume to keep its finished runs and run the missing ones, "
        "or --overwrite to start afresh (its files are replaced as the new ones are written), or give another folder"
    )


@dataclasses.dataclass
class Earlier:
    """What --resume keeps of the comparison in --out: the rows of its complete runs and its settings.json."""

    rows: list[dict[str, Any]] = dataclasses.field(default_factory=list)
    done: set[tuple[str, int]] = dataclasses.field(default_factory=set)  # (algo, seed) of the complete runs
    redo: list[tuple[str, int]] = dataclasses.field(default_factory=list)  # partial runs: rows dropped, run again
    record: dict[str, Any] | None = None

    def joined(self, settings: report.Settings) -> dict[str, Any]:
        """Algorithms, seeds and config of the new comparison and of the earlier one: the summary covers both."""
        if self.record is None:
            return {}
        only_earlier = [algo for algo in self.record["algos"] if algo not in settings.algos]
        seeds = {*settings.seeds, *self.record["seeds"], *(seed for _, seed in self.done)}
        config = {**settings.config, **{algo: self.record["config"][algo] for algo in only_earlier}}
        return {"algos": [*settings.algos, *only_earlier], "seeds": sorted(seeds), "config": config}


def earlier_runs(out: Path, record: dict[str, Any]) -> Earlier:
    """The complete runs of --out's runs.csv, made with the settings of `record` (its settings.json says so).

    Nothing without a runs.csv. CliError for a runs.csv without a readable settings.json, one with other
    settings (its rows would not compare with new ones), or one whose rows cannot be read.
    """
    runs_csv = out / "runs.csv"
    if not runs_csv.is_file():
        return Earlier()
    earlier = _earlier_settings(runs_csv, out / report.SETTINGS_FILE)
    differences = report.settings_differences(earlier, record)
    if differences:
        raise CliError(
            f"--resume: {runs_csv} was made with other settings ({'; '.join(differences)}), so its rows would not "
            "compare with new ones; rerun with its settings, or use --overwrite or another --out"
        )
    try:
        rows = report.load_rows(runs_csv)
    except (OSError, ValueError) as error:
        reason = error_text(error)
        raise CliError(f"--resume: {runs_csv} cannot be read as the runs of a comparison: {reason}") from None
    unknown = sorted({row["algo"] for row in rows} - set(earlier["algos"]))
    if unknown:
        raise CliError(f"--resume: {runs_csv} has rows of {', '.join(unknown)}, which its settings.json does not list")
    return _split_runs(rows, record["timesteps"], earlier)


def _earlier_settings(runs_csv: Path, path: Path) -> dict[str, Any]:
    """The settings.json beside an earlier runs.csv; CliError when it is missing or unreadable."""
    if not path.is_file():
        raise CliError(
            f"--resume: {runs_csv} has no {path.name} beside it, so what its rows were made with is unknown "
            "(an older sb3-mc?); use --overwrite or another --out"
        )
    try:
        return report.read_settings(path)
    except (OSError, ValueError) as error:
        reason = error_text(error)
        raise CliError(f"--resume: {path} cannot be read: {reason}; use --overwrite or another --out") from None


def _split_runs(rows: list[dict[str, Any]], timesteps: int, record: dict[str, Any]) -> Earlier:
    """Keep the complete runs (last checkpoint at the budget, no checkpoint twice); drop the others' rows."""
    runs: dict[tuple[str, int], list[dict[str, Any]]] = {}
    for row in rows:
        runs.setdefault((row["algo"], row["seed"]), []).append(row)
    earlier = Earlier(record=record)
    for key, run in runs.items():
        steps = [row["timesteps"] for row in run]
        if max(steps) >= timesteps and len(set(steps)) == len(steps):
            earlier.rows += run
            earlier.done.add(key)
        else:
            earlier.redo.append(key)
    return earlier


class Outputs:
    """runs.csv and settings.json in --out, replaced (atomically) after each finished run and at the end.

    runs.csv first: a crash between the two leaves a runs.csv whose settings.json is missing or older, which
    --resume refuses (when the settings differ) rather than mixing rows of two settings.
    """

    def __init__(self, out: Path, settings: report.Settings, rows: list[dict[str, Any]]) -> None:
        self.settings_path = out / report.SETTINGS_FILE
        self.record = report.settings_record(settings)
        self.writer = report.CsvWriter(out / "runs.csv", settings.algos, rows)

    def add(self, rows: list[dict[str, Any]]) -> None:
        with shielded():  # runs.csv and settings.json are replaced together
            self.writer.add(rows)
            report.write_settings(self.settings_path, self.record)

    def save(self) -> None:
        with shielded():  # runs.csv and settings.json are replaced together
            self.writer.finalize()
            report.write_settings(self.settings_path, self.record)
