"""docs/compare_4x3 is what docs/compare.md's command made, and it can be resumed: the same command with --resume
on a copy of the folder runs nothing and writes the same runs.csv, settings.json and summary.md."""

from __future__ import annotations

import re
import shlex
import shutil
from pathlib import Path

from test_compare import compare

from sb3_mc.cli.compare.report import read_rows

REPO = Path(__file__).resolve().parent.parent
FOLDER = REPO / "docs" / "compare_4x3"


def docs_command() -> list[str]:
    """The arguments of docs/compare.md's first `sb3-mc compare` command (its line continuations joined)."""
    text = (REPO / "docs" / "compare.md").read_text()
    match = re.search(r"^sb3-mc compare (.*?--out \S+)$", text.replace("\\\n", " "), flags=re.MULTILINE)
    assert match, "docs/compare.md has no sb3-mc compare command"
    return shlex.split(match.group(1))


def test_the_docs_comparison_resumes_to_the_same_folder_without_running_anything(tmp_path, capsys):
    arguments = docs_command()
    at = arguments.index("--out")
    assert arguments[at + 1] == "runs/compare_4x3"
    del arguments[at : at + 2]
    copy = tmp_path / "compare_4x3"
    shutil.copytree(FOLDER, copy)
    before = {name: (FOLDER / name).read_text() for name in ("runs.csv", "settings.json", "summary.md")}
    assert compare(copy, *arguments, "--resume") == 0
    assert "nothing to run: rebuilding curves.png, profiles.png and summary.md" in capsys.readouterr().err
    for name, text in before.items():
        assert (copy / name).read_text() == text, name
    rows = read_rows(copy / "runs.csv")
    algos = ["mc", "mc-off-policy", "ppo", "a2c", "dqn", "qrdqn"]
    assert sorted({(row["algo"], row["seed"]) for row in rows}) == sorted((a, s) for a in algos for s in range(10))
    assert len(rows) == 6 * 10 * 200  # a checkpoint every 1,500 of 300,000 steps
