"""Test-suite set-up: tests that share a module-scoped fixture run in one pytest-xdist worker.

`make test` runs pytest on two workers (`-n 2 --dist loadgroup`). Under xdist each worker builds a module's
fixtures for itself, so a module fixture that trains a model or runs many commands would be built once per
worker that runs one of its tests. Putting the tests that use such a fixture into one xdist group sends them to
one worker and builds the fixture once; the other tests of the file are still spread over the workers.
"""

from __future__ import annotations

import numpy as np
import pytest

import envs
from sb3_mc.dp import value_iteration


def _module_fixtures(item: pytest.Item) -> list[str]:
    """The names of the module-scoped fixtures that `item` uses, directly or through other fixtures."""
    info = getattr(item, "_fixtureinfo", None)
    if info is None:
        return []
    names = []
    for name in info.names_closure:
        definitions = info.name2fixturedefs.get(name, ())
        if definitions and definitions[-1].scope == "module":
            names.append(name)
    return names


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        if _module_fixtures(item):
            item.add_marker(pytest.mark.xdist_group(item.nodeid.split("::")[0]))


@pytest.fixture(scope="module")
def optimal_policy() -> np.ndarray:
    """The 4x3 world's optimal policy at gamma 1 (value iteration), the target of the prediction tests."""
    return np.asarray(value_iteration(envs.GridWorldEnv(), gamma=1.0).policy)
