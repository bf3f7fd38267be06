"""The learn loop gives the same tables as version 0.1.0's did for the same seeds.

Each run of `learn_reference.RUNS` (control, off-policy control and prediction on- and off-policy; native
VecEnvs of 16 to 4096 copies, episodes of a few steps and of hundreds, a Gymnasium env from its id) is learnt
again and compared with the tables that commit c4f5284 wrote to tests/data/learn_reference.npz.

Integer tables (visit counts, greedy actions) must be equal: the same episodes, the same updates. Float tables
must agree to a relative 1e-12: numpy picks its SIMD kernels by the CPU it runs on (AVX2 on one machine,
AVX-512 on another), and those can round the last bit of a sum or a power differently (seen: 1 to 4 units in
the last place, a relative 8e-16 at most, on an AMD EPYC without AVX-512 against the tables written on another).
An update that changed one return would move its state's mean by far more than that.
"""

from __future__ import annotations

import numpy as np
import pytest
from learn_reference import REFERENCE, RUNS, tables

RTOL = 1e-12  # a few thousand units in the last place: CPUs round apart, a changed update does not hide in it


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
        if np.issubdtype(value.dtype, np.floating):
            np.testing.assert_allclose(learnt[key], value, rtol=RTOL, atol=0.0, err_msg=f"{name}: {key}")
        else:
            np.testing.assert_array_equal(learnt[key], value, err_msg=f"{name}: {key}")
