"""The learn loop gives the same tables, bit for bit, as version 0.1.0's did for the same seeds.

Each run of `learn_reference.RUNS` (control, off-policy control and prediction on- and off-policy; native
VecEnvs of 16 to 4096 copies, episodes of a few steps and of hundreds, a Gymnasium env from its id) is learnt
again and compared with the tables that commit c4f5284 wrote to tests/data/learn_reference.npz.
"""

from __future__ import annotations

import numpy as np
import pytest
from learn_reference import REFERENCE, RUNS, tables


@pytest.fixture(scope="module")
def reference() -> dict[str, np.ndarray]:
    with np.load(REFERENCE) as data:
        return {key: data[key] for key in data.files}


@pytest.mark.parametrize("name", RUNS)
def test_the_tables_are_those_of_version_0_1_0(reference, name):
    learnt = tables(name)
    expected = {key.split("/", 1)[1]: value for key, value in reference.items() if key.startswith(name + "/")}
    assert sorted(learnt) == sorted(expected)
    for key, value in expected.items():
        assert learnt[key].dtype == value.dtype, key
        np.testing.assert_array_equal(learnt[key], value, err_msg=f"{name}: {key}")
