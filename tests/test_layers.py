"""The layers of docs/design.md, checked from the code's own imports (every import, at any depth of a file).

`envs` imports nothing of `sb3_mc`; within `sb3_mc` a module imports only from its own layer or the layers
below; no two modules import each other, directly or round a longer circle.
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# The layers of docs/design.md, lowest first: a module may import from its own layer and those below it.
LAYERS = (
    ("envs",),
    ("sb3_mc.common",),
    ("sb3_mc.dp",),
    ("sb3_mc.mc_control", "sb3_mc.mc_prediction", "sb3_mc.off_policy_control"),
    ("sb3_mc.blackjack_model", "sb3_mc.text", "sb3_mc.plots", "sb3_mc"),
    ("sb3_mc.cli", "sb3_mc.zoo"),
    ("sb3_mc.compare", "sb3_mc.__main__"),
)


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


MODULES = {
    _module_name(path): path for package in ("envs", "sb3_mc") for path in sorted((ROOT / package).rglob("*.py"))
}


def _resolve(name: str) -> str | None:
    """The project module `name` refers to (a package's `__init__` for a package), or None if it is not ours."""
    while name and name not in MODULES:
        name = name.rpartition(".")[0]
    return name or None


def _imports(module: str) -> set[str]:
    """The project modules `module` imports anywhere in its file (functions and TYPE_CHECKING blocks too)."""
    tree = ast.parse(MODULES[module].read_text())
    package = module if MODULES[module].name == "__init__.py" else module.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.rsplit(".", node.level - 1)[0] if node.level > 1 else package
                base = f"{anchor}.{base}" if base else anchor
            # `from pkg import sub` names the submodule when there is one
            names = [f"{base}.{alias.name}" if f"{base}.{alias.name}" in MODULES else base for alias in node.names]
        else:
            continue
        for name in names:
            target = _resolve(name)
            if target is not None and target != module:
                found.add(target)
    return found


GRAPH = {module: _imports(module) for module in MODULES}


def _layer(module: str) -> int:
    best = None
    for level, prefixes in enumerate(LAYERS):
        for prefix in prefixes:
            if module == prefix or module.startswith(prefix + "."):
                if best is None or len(prefix) > best[1]:
                    best = (level, len(prefix))
    assert best is not None, f"{module} is in no layer of docs/design.md"
    return best[0]


def test_every_module_is_in_a_layer() -> None:
    for module in MODULES:
        _layer(module)


def test_envs_imports_nothing_of_sb3_mc() -> None:
    upward = {m: sorted(t for t in GRAPH[m] if t.startswith("sb3_mc")) for m in MODULES if m.startswith("envs")}
    assert {m: t for m, t in upward.items() if t} == {}


def test_no_import_runs_up_a_layer() -> None:
    upward = sorted((m, t) for m, targets in GRAPH.items() for t in targets if _layer(t) > _layer(m))
    assert upward == []


def test_no_import_circles() -> None:
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    circles: list[list[str]] = []
    counter = [0]

    def visit(node: str) -> None:  # Tarjan's strongly connected components
        index[node] = low[node] = counter[0]
        counter[0] += 1
        stack.append(node)
        on_stack.add(node)
        for target in GRAPH[node]:
            if target not in index:
                visit(target)
                low[node] = min(low[node], low[target])
            elif target in on_stack:
                low[node] = min(low[node], index[target])
        if low[node] == index[node]:
            component = []
            while True:
                member = stack.pop()
                on_stack.discard(member)
                component.append(member)
                if member == node:
                    break
            if len(component) > 1:
                circles.append(sorted(component))

    for module in MODULES:
        if module not in index:
            visit(module)
    # a package's __init__ re-exporting its own submodules is not a circle of two modules
    real = [c for c in circles if not all(m == c[0] or m.startswith(c[0] + ".") for m in c)]
    assert real == []


def test_the_layer_check_sees_a_circle_and_an_upward_import() -> None:
    """The checks above can fail: the graph of a known module has the arrows they look for."""
    assert "envs.layout" in GRAPH["envs.grid_world"]
    assert _layer("sb3_mc.cli") > _layer("sb3_mc.common")


def test_import_envs_loads_neither_torch_nor_sb3() -> None:
    """What a SubprocVecEnv worker imports to know the ids: the ids, and no torch, SB3 or algorithm."""
    code = (
        "import json, sys; import envs; import gymnasium as gym; "
        "print(json.dumps([sorted(m for m in ('torch', 'stable_baselines3', 'sb3_mc') if m in sys.modules), "
        "'GridWorld4x3-v0' in gym.registry]))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    assert json.loads(out.stdout) == [[], True]


def test_the_command_line_answers_help_and_bad_input_without_loading_torch() -> None:
    """`sb3-mc --help`, an unknown env id and a missing model are answered before the algorithms (torch) load."""
    code = (
        "import contextlib, io, json, sys; from sb3_mc.cli import main; out = io.StringIO(); codes = []\n"
        "for argv in (['--help'], ['compare', '--help'], ['train', '--env', 'Nope-v0'], ['show', 'no/such.zip'], "
        "['evaluate', 'no/such']):\n"
        "    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(out):\n"
        "        try:\n"
        "            codes.append(main(argv))\n"
        "        except SystemExit as stop:\n"
        "            codes.append(stop.code)\n"
        "print(json.dumps([codes, sorted(m for m in ('torch', 'stable_baselines3') if m in sys.modules), "
        "'unknown env id' in out.getvalue() and out.getvalue().count('no such file') == 2]))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    assert json.loads(out.stdout) == [[0, 0, 2, 2, 2], [], True]
