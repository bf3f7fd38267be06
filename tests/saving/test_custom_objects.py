"""`load(path, custom_objects=...)` replaces the saved objects it names without reading them, as SB3's load does
(SB3's own test_load_invalid_object): a schedule that cannot be deserialized loads with no warning at all."""

from __future__ import annotations

import base64
import io
import json
import warnings
import zipfile
from pathlib import Path

import numpy as np
import pytest

from sb3_mc import MonteCarloControl

ENV = "GridWorld4x3-v0"


def unreadable_schedule(tmp_path: Path) -> tuple[Path, MonteCarloControl]:
    """A model saved with a schedule `epsilon` whose pickle is then spoilt, as SB3's test does it: the code type it
    names no longer exists, so it cannot be deserialized anywhere (an AttributeError when read)."""
    model = MonteCarloControl("TabularPolicy", ENV, epsilon=lambda progress: 0.2 * progress, seed=0).learn(300)
    path = tmp_path / "model.zip"
    model.save(path)
    with zipfile.ZipFile(path) as archive:
        members = {name: archive.read(name) for name in archive.namelist()}
    data = json.loads(members["data"])
    pickled = base64.b64decode(data["epsilon"][":serialized:"])
    assert b"CodeType" in pickled
    data["epsilon"][":serialized:"] = base64.b64encode(pickled.replace(b"CodeType", b"CodeTyps")).decode()
    members["data"] = json.dumps(data).encode()
    with zipfile.ZipFile(path, "w") as archive:
        for name, content in members.items():
            archive.writestr(name, content)
    return path, model


def test_a_custom_object_is_not_read_and_nothing_is_warned(tmp_path):
    path, trained = unreadable_schedule(tmp_path)
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        loaded = MonteCarloControl.load(path, custom_objects={"epsilon": 0.1})
    assert [str(warning.message) for warning in record] == []
    assert loaded.epsilon == 0.1
    np.testing.assert_array_equal(loaded.q_table, trained.q_table)
    loaded.set_env(trained.get_env())
    loaded.learn(100, reset_num_timesteps=False)
    assert loaded.exploration_rate == 0.1  # the given constant, not the saved schedule


@pytest.mark.parametrize("source", ["env id", "file object"])
def test_no_warning_with_an_env_id_or_a_file_object_either(tmp_path, source):
    path, _ = unreadable_schedule(tmp_path)
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        if source == "env id":
            loaded = MonteCarloControl.load(path, env=ENV, custom_objects={"epsilon": 0.1})
        else:
            loaded = MonteCarloControl.load(io.BytesIO(path.read_bytes()), custom_objects={"epsilon": 0.1})
    assert [str(warning.message) for warning in record] == []
    assert loaded.epsilon == 0.1


def test_without_custom_objects_sb3_warns_once_and_the_default_is_kept(tmp_path):
    path, _ = unreadable_schedule(tmp_path)
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        loaded = MonteCarloControl.load(path)
    messages = [str(warning.message) for warning in record]
    assert len(messages) == 1 and messages[0].startswith("Could not deserialize object epsilon. Consider using")
    assert loaded.epsilon == 0.0  # the constructor's default: SB3 leaves an unreadable object out
