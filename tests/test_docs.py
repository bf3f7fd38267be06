"""Every example in README.md and docs/*.md runs, so that the docs cannot drift from the code.

The fenced blocks of each page are read in order and numbered per page (1, 2, ... over its ```python and
```bash blocks; blocks tagged `text`, or untagged, are output and are not run):

- a ```python block is executed in a fresh namespace (`__name__ == "__main__"`) in this process, inside a
  temporary folder, its printed output captured;
- a ```bash block runs in a temporary folder that links to the repository's `examples/` and `bench/`, line by
  line as bash would run it with the venv active (`sb3-mc`, `sb3-mc-zoo` and `python` are the venv's), in a
  process forked from this one (see doc_shell.py: that saves starting Python and importing torch each time);
- a block whose first line is `# not run by the tests: <reason>` is skipped with that reason (`make`,
  `pip install`, benchmarks that take minutes);
- a block whose first line is `# file: <path>` shows a file of the repository: it must equal that file.

SMALLER lists, per (page, block number), the budgets a block runs with here instead of the ones it shows: each
`(old, new)` pair is a plain text replacement, and `old` must occur in the block. A ```text block right after a
block (nothing but blank lines between) is its output: every line of it but `...` must be in what the block
prints, unless the block runs with smaller budgets; EXPECT lists, per block, more text its output must contain.
Blocks that take more than a few seconds even then (worker processes, PPO, RL Zoo) are marked `slow` (a marker
registered in pyproject.toml: `pytest -m 'not slow'` leaves them out).
"""

from __future__ import annotations

import contextlib
import io
import os
import re
from dataclasses import dataclass
from pathlib import Path

import pytest
from doc_shell import commands_of, run_block

REPO = Path(__file__).resolve().parent.parent
PAGES = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]
NOT_RUN = "# not run by the tests:"
FILE = "# file:"
FENCE = re.compile(r"^```(\S*)\s*(.*)$")

# (page, block number) -> [(text shown, text run instead), ...]: smaller budgets for the test run
SMALLER: dict[tuple[str, int], list[tuple[str, str]]] = {
    ("README.md", 6): [("--seeds 3 --timesteps 300000", "--seeds 1 --timesteps 2000 --eval-every 1000 --workers 1")],
    ("README.md", 7): [("-n 100000", "-n 20000"), ("-n 1000", "-n 300")],
    ("docs/algorithms.md", 1): [("200_000", "20_000"), ("1_000_000", "100_000")],
    ("docs/algorithms.md", 6): [("1_000_000", "200_000")],
    ("docs/algorithms.md", 9): [("1_000_000", "200_000")],
    ("docs/cli.md", 2): [
        ("--timesteps 500000", "--timesteps 20000"),
        ("--timesteps 300000", "--timesteps 20000"),
        ("--timesteps 2000000", "--timesteps 200000"),
    ],
    ("docs/compare.md", 5): [("--timesteps 2000", "--timesteps 1000"), ("--eval-every 1000", "--eval-every 500")],
    ("docs/compare.md", 2): [
        ("--seeds 5 --timesteps 200000", "--seeds 1 --timesteps 2000 --eval-every 1000 --workers 1"),
        ("--seeds 8 --timesteps 200000", "--seeds 2 --timesteps 2000 --eval-every 1000 --workers 1"),
    ],
    ("docs/dp.md", 3): [("--worlds 4x3 grid100", "--worlds 4x3")],
    ("docs/other_envs.md", 3): [("--timesteps 100000", "--timesteps 2000 --eval-every 1000 --workers 1")],
    ("docs/other_envs.md", 5): [("--timesteps 200000", "--timesteps 5000")],
    ("docs/other_envs.md", 6): [("400_000", "5_000")],
    ("docs/results.md", 9): [("--n-envs 4096 --steps 2000 --repeats 5", "--n-envs 64 --steps 20 --repeats 1")],
    ("docs/rl_zoo.md", 2): [
        ("-n 500000", "-n 16000"),
        ("--eval-freq 50000", "--eval-freq 8000"),
        ("--save-freq 100000", "--save-freq 8000"),  # RL Zoo counts it in steps of all 16 envs
        ("-n 1000", "-n 300"),
        ("--load-checkpoint 200000", "--load-checkpoint 8000"),
    ],
    ("docs/rl_zoo.md", 3): [
        ("--n-trials 20", "--n-trials 2"),
        ("-n 50000", "-n 2000"),
        ("--eval-episodes 50", "--eval-episodes 5"),
    ],
}

# (page, block number) -> text its output must contain (besides a ```text block right after it)
EXPECT: dict[tuple[str, int], list[str]] = {
    ("README.md", 7): ["Mean reward:"],
    ("docs/algorithms.md", 1): ["(12, 4)", "mean return"],
    ("docs/algorithms.md", 6): ["(704,)"],
    ("docs/algorithms.md", 9): ["(12, 4)", "(704,)"],
    ("docs/compare.md", 2): ["| mc |", "| dqn |", "learning_rate: lin_5e-4"],
    ("docs/other_envs.md", 3): [
        "value of this policy from the env's start: -6.0000 (optimal: -6.0000, dynamic programming)",
        "MyMaze-v0: mean return -6.0000 +/- 0.0000 over 100 episodes",
    ],
    ("docs/other_envs.md", 5): ["19Walk-v0: mean return"],
}

# blocks that take more than a few seconds of CPU even with the budgets above (worker processes, PPO, RL Zoo)
SLOW: set[tuple[str, int]] = {
    ("README.md", 7),
    ("docs/compare.md", 2),
    ("docs/other_envs.md", 3),
    ("docs/rl_zoo.md", 2),
    ("docs/rl_zoo.md", 3),
}


@dataclass
class Block:
    """One fenced block of a page: its language, its text and where it is."""

    page: str
    number: int
    line: int
    language: str
    text: str
    shown_output: str | None = None  # a ```text block right after it (blank lines between at most)

    @property
    def key(self) -> tuple[str, int]:
        return (self.page, self.number)


def blocks_of(path: Path) -> list[Block]:
    """The ```python and ```bash blocks of a Markdown page, numbered from 1 in order, with their shown output."""
    page = path.relative_to(REPO).as_posix()
    found: list[Block] = []
    lines = path.read_text().splitlines()
    i = 0
    after_runnable = -1  # the line after the last python/bash block's closing fence
    while i < len(lines):
        match = FENCE.match(lines[i])
        if not match:
            i += 1
            continue
        start, language = i, match.group(1)
        end = start + 1
        while end < len(lines) and not lines[end].startswith("```"):
            end += 1
        body = lines[start + 1 : end]
        i = end + 1
        if language in ("python", "bash"):
            found.append(Block(page, len(found) + 1, start + 1, language, "\n".join(body) + "\n"))
            after_runnable = i
        elif language == "text" and after_runnable >= 0 and not any(x.strip() for x in lines[after_runnable:start]):
            found[-1].shown_output = "\n".join(body)
            after_runnable = -1
    return found


ALL_BLOCKS = [block for path in PAGES for block in blocks_of(path)]


def _commands(block: Block) -> object:
    """What a block runs, comments and layout aside: two blocks that run the same are run once."""
    text = _runnable_text(block)
    if block.language == "bash":
        return ("bash", commands_of(text))
    return ("python", [line.split("#")[0].rstrip() for line in text.splitlines() if line.split("#")[0].strip()])


def _same_as_earlier() -> dict[tuple[str, int], str]:
    """Blocks that run exactly what an earlier block runs (the README repeats a few docs examples)."""
    first: dict[str, Block] = {}
    same: dict[tuple[str, int], str] = {}
    for block in ALL_BLOCKS:
        what = repr(_commands(block))
        if what in first:
            same[block.key] = f"{first[what].page}:{first[what].number}"
        else:
            first[what] = block
    return same


def _keys_run_by(block: Block) -> list[tuple[str, int]]:
    """The block's own key and those of the later blocks that run the same (their checks are made here)."""
    return [block.key, *(key for key, first in SAME.items() if first == f"{block.page}:{block.number}")]


def _param(block: Block):
    marks = [pytest.mark.slow] if set(_keys_run_by(block)) & SLOW else []
    return pytest.param(block, id=f"{block.page}:{block.number}", marks=marks)


def _runnable_text(block: Block) -> str:
    text = block.text
    for old, new in SMALLER.get(block.key, []):
        assert old in text, f"{block.page} block {block.number} (line {block.line}) no longer shows {old!r}"
        text = text.replace(old, new)
    return text


def _run_python(text: str, folder: Path, name: str) -> str:
    out = io.StringIO()
    namespace = {"__name__": "__main__"}
    here = os.getcwd()
    os.chdir(folder)
    try:
        with contextlib.redirect_stdout(out):
            exec(compile(text, name, "exec"), namespace)
    finally:
        os.chdir(here)
    return out.getvalue()


def _run_bash(text: str, folder: Path, name: str) -> str:
    for linked in ("examples", "bench"):
        (folder / linked).symlink_to(REPO / linked, target_is_directory=True)
    code, output = run_block(text, folder)
    assert code == 0, f"{name} failed ({code}):\n{output[-5000:]}"
    return output


SAME = _same_as_earlier()
BY_KEY = {block.key: block for block in ALL_BLOCKS}


def test_every_page_has_its_tables_right():
    """Every key of SMALLER, EXPECT and SLOW names a block that exists, so that none goes stale unseen."""
    keys = {block.key for block in ALL_BLOCKS}
    for table in (SMALLER, EXPECT, SLOW):
        assert set(table) <= keys, sorted(set(table) - keys)
    assert any(block.page == "README.md" for block in ALL_BLOCKS)


@pytest.mark.parametrize("block", [_param(block) for block in ALL_BLOCKS])
def test_doc_example_runs(block: Block, tmp_path: Path):
    """Run one example block (see the module docstring) and check the output the docs show for it."""
    first = block.text.lstrip().splitlines()[0] if block.text.strip() else ""
    name = f"{block.page} block {block.number} (line {block.line})"
    if first.startswith(NOT_RUN):
        reason = first[len(NOT_RUN) :].strip()
        assert reason, f"{name}: say why it is not run"
        pytest.skip(f"{name}: {reason}")
    if first.startswith(FILE):
        shown = block.text.split("\n", 1)[1]
        path = REPO / first[len(FILE) :].strip()
        assert path.is_file(), f"{name} shows {path}, which is not there"
        assert path.read_text() == shown, f"{name} no longer matches {path}"
        return
    if block.key in SAME:
        pytest.skip(f"{name} runs what {SAME[block.key]} runs, and is checked there")
    text = _runnable_text(block)
    output = (_run_python if block.language == "python" else _run_bash)(text, tmp_path, name)
    expected: list[str] = []
    for key in _keys_run_by(block):
        expected += EXPECT.get(key, [])
        shown = BY_KEY[key].shown_output
        if shown is not None and key not in SMALLER:
            expected += [line.rstrip() for line in shown.splitlines() if line.strip() not in ("", "...")]
    for line in expected:
        assert line in output, f"{name}: {line!r} not in its output:\n{output[-3000:]}"
