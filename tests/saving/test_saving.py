"""Nothing a user made is lost: atomic model and picture saves, `train` saving first and on Ctrl-C, the env's
identity checked on load, a seeded random target policy."""

import os
import signal
import subprocess
import sys
import threading
import time
import warnings
import zipfile
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3 import PPO

from envs import GridWorldVecEnv
from sb3_mc import MonteCarloControl, MonteCarloPrediction, plots
from sb3_mc.cli import main
from sb3_mc.common.atomic import atomic_path, write_text

# 4 KB file-size limit for the child only (SIGXFSZ ignored, so a write past it fails with EFBIG).
LIMITED_SAVE = r"""
import resource, signal, sys
from sb3_mc import MonteCarloControl
model = MonteCarloControl.load(sys.argv[1])
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
resource.setrlimit(resource.RLIMIT_FSIZE, (4096, 4096))
try:
    model.save(sys.argv[1])
except OSError as error:
    print("failed:", error.errno)
"""

THREE_BY_FOUR = {"rows": 4, "cols": 3, "obstacles": [(1, 1)], "terminals": {(0, 2): 1.0, (1, 2): -1.0}}


def trained(seed: int = 0, steps: int = 3000) -> MonteCarloControl:
    model = MonteCarloControl("TabularPolicy", GridWorldVecEnv(4, seed=seed, exploring_starts=True), seed=seed)
    return model.learn(steps)


def leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.endswith(".tmp"))


def test_a_save_that_fails_half_way_leaves_the_previous_model_whole(tmp_path):
    path = tmp_path / "model.zip"
    model = trained()
    model.save(path)
    before = path.read_bytes()
    assert len(before) > 4096  # so the limit cuts the new file
    result = subprocess.run([sys.executable, "-c", LIMITED_SAVE, str(path)], capture_output=True, text=True)
    assert "failed: 27" in result.stdout, result.stdout + result.stderr  # EFBIG
    assert path.read_bytes() == before and leftovers(tmp_path) == []
    assert np.array_equal(MonteCarloControl.load(path).q_table, model.q_table)


def test_a_writer_that_raises_leaves_the_previous_model_and_no_temporary_file(tmp_path, monkeypatch):
    path = tmp_path / "model"
    trained(0).save(path)
    before = (tmp_path / "model.zip").read_bytes()
    calls = []

    def failing_writestr(self, *args, **kwargs):
        calls.append(1)
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(zipfile.ZipFile, "writestr", failing_writestr)
    with pytest.raises(OSError, match="No space left"):
        trained(1).save(path)
    assert calls and (tmp_path / "model.zip").read_bytes() == before and leftovers(tmp_path) == []


def test_an_interrupted_save_leaves_the_previous_model(tmp_path, monkeypatch):
    path = tmp_path / "model.zip"
    trained(0).save(path)
    before = path.read_bytes()
    original = zipfile.ZipFile.writestr

    def interrupted(self, name, *args, **kwargs):
        if str(getattr(name, "filename", name)) == "_stable_baselines3_version":  # after "data" and the tensors
            raise KeyboardInterrupt
        return original(self, name, *args, **kwargs)

    monkeypatch.setattr(zipfile.ZipFile, "writestr", interrupted)
    with pytest.raises(KeyboardInterrupt):
        trained(1).save(path)
    assert path.read_bytes() == before and leftovers(tmp_path) == []


def test_loads_during_saves_always_see_a_whole_model(tmp_path):
    path = tmp_path / "model.zip"
    models = [trained(0), trained(1)]
    models[0].save(path)
    tables = [m.q_table.copy() for m in models]
    stop, errors, saves = threading.Event(), [], [0]

    def keep_saving():
        while not stop.is_set():
            models[saves[0] % 2].save(path)
            saves[0] += 1

    saver = threading.Thread(target=keep_saving)
    saver.start()
    loads = 0
    try:
        deadline = time.monotonic() + 3
        while time.monotonic() < deadline:
            try:
                q = MonteCarloControl.load(path).q_table
            except Exception as error:  # a torn file
                errors.append(repr(error))
                continue
            loads += 1
            assert any(np.array_equal(q, t) for t in tables)
    finally:
        stop.set()
        saver.join()
    assert saves[0] >= 10 and loads >= 10 and errors == []
    assert leftovers(tmp_path) == []


def test_a_saved_model_keeps_the_permissions_of_the_file_it_replaces(tmp_path):
    path = tmp_path / "model.zip"
    trained().save(path)
    path.chmod(0o640)
    trained().save(path)
    assert path.stat().st_mode & 0o777 == 0o640


def test_save_keeps_sb3s_conventions_for_names_and_file_objects(tmp_path):
    model = trained()
    model.save(tmp_path / "sub" / "m")  # a missing folder is made, ".zip" added
    assert (tmp_path / "sub" / "m.zip").is_file()
    with open(tmp_path / "f.zip", "wb") as file:
        model.save(file)
    assert np.array_equal(MonteCarloControl.load(tmp_path / "f.zip").q_table, model.q_table)


def test_atomic_text_and_pictures_leave_the_old_file_on_failure(tmp_path, monkeypatch):
    text = write_text(tmp_path / "summary.md", "old\n")
    with pytest.raises(RuntimeError), atomic_path(text) as temporary:
        temporary.write_text("half")
        raise RuntimeError("in the middle")
    assert text.read_text() == "old\n" and leftovers(tmp_path) == []
    png = tmp_path / "grid.png"
    model = trained()
    layout = model.env.unwrapped.layout
    plots.save_grid_heatmap(layout, model.q_table.max(axis=1), model.greedy_policy, png)
    before = png.read_bytes()
    from matplotlib.figure import Figure

    def broken(self, *args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(Figure, "savefig", broken)
    with pytest.raises(OSError):
        plots.save_grid_heatmap(layout, model.q_table.max(axis=1), model.greedy_policy, png)
    assert png.read_bytes() == before and leftovers(tmp_path) == []


# ------------------------------------------------------------------------------------------ identity
def test_loading_into_another_world_with_the_same_spaces_warns(tmp_path):
    path = tmp_path / "m.zip"
    trained().save(path)
    with pytest.warns(
        UserWarning, match=r"trained on a grid world of 3 rows x 4 columns .* loaded into a grid world of 4 rows x 3"
    ):
        MonteCarloControl.load(path, env=GridWorldVecEnv(2, **THREE_BY_FOUR))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        MonteCarloControl.load(path, env=GridWorldVecEnv(2))  # the same world, native or not
        MonteCarloControl.load(path, env=GridWorldVecEnv(2, exploring_starts=True))
        MonteCarloControl.load(path)


def test_the_identity_of_a_registered_env_is_its_id_and_kwargs(tmp_path):
    path = tmp_path / "lake.zip"
    MonteCarloControl("TabularPolicy", "FrozenLake-v1", epsilon=0.1, seed=0).learn(500).save(path)
    eight = gym.make("FrozenLake-v1", map_name="8x8")
    with pytest.raises(ValueError, match="spaces do not match"):  # 64 states: refused by SB3 already
        MonteCarloControl.load(path, env=eight)
    slippery = gym.make("FrozenLake-v1", desc=["SFFF", "FHFH", "FFFH", "HFFG"], is_slippery=False)
    with pytest.warns(UserWarning, match=r"FrozenLake-v1\(map_name='4x4'\) but is loaded into FrozenLake-v1\(desc="):
        MonteCarloControl.load(path, env=slippery)


# ------------------------------------------------------------------------------------------ train
def test_train_saves_before_it_prints(tmp_path, monkeypatch, capsys):
    import sb3_mc.cli.train as cli

    def out_of_memory(*args, **kwargs):
        raise MemoryError

    monkeypatch.setattr(cli, "optimum", out_of_memory)
    save = tmp_path / "m"
    code = main(["train", "--env", "GridWorld4x3-v0", "--timesteps", "2000", "--no-progress", "--save", str(save)])
    assert code == 1  # the printout failed ...
    assert MonteCarloControl.load(save).num_timesteps == 2000  # ... but the model was saved first
    assert "saved to" in capsys.readouterr().out


def wait_for(predicate, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.05)
    return False


def interrupt_while_training(command: list[str], folder: Path, trains_for: float = 2.0) -> tuple[int, str, str]:
    """Run `command` (an `sb3-mc train`), send it SIGINT `trains_for` seconds after it has said it starts training,
    and return its exit code, stdout and stderr. Waiting for that line, not a fixed time, keeps a slow start (the
    imports on a busy machine) from being interrupted before learn has begun."""
    out_path, err_path = folder / "stdout.txt", folder / "stderr.txt"
    with out_path.open("w") as out, err_path.open("w") as err:
        process = subprocess.Popen(
            command, stdout=out, stderr=err, text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"}
        )
        try:
            began = wait_for(lambda: "training " in out_path.read_text() or process.poll() is not None, 120.0)
            assert began and process.poll() is None, (out_path.read_text(), err_path.read_text())
            assert not wait_for(lambda: process.poll() is not None, trains_for), err_path.read_text()
            process.send_signal(signal.SIGINT)
            process.wait(timeout=60)
        finally:
            if process.poll() is None:
                process.kill()
                process.wait()
    return process.returncode, out_path.read_text(), err_path.read_text()


@pytest.mark.parametrize("with_log", [False, True])
def test_ctrl_c_in_train_saves_what_was_learnt_and_exits_130(tmp_path, with_log):
    save, log = tmp_path / "m", tmp_path / "log"
    command = [sys.executable, "-m", "sb3_mc", "train", "--env", "GridWorld-v0", "--env-kwargs"]
    command += ['{"rows": 20, "cols": 20}', "--timesteps", "1000000000", "--no-progress", "--save", str(save)]
    command += ["--log-dir", str(log), "--log-interval", "1"] if with_log else []
    code, out, err = interrupt_while_training(command, tmp_path)
    assert code == 130, err
    assert "Traceback" not in err and "interrupted after" in err and "the model is saved" in err
    assert f"saved to {save}.zip (interrupted after" in out
    model = MonteCarloControl.load(save)
    assert 0 < model.num_timesteps < 1_000_000_000 and model.visited.any()
    if with_log:
        assert (log / "progress.csv").stat().st_size > 0 and (log / "learning_curves.png").is_file()


def test_ctrl_c_in_train_without_save_says_nothing_was_saved(tmp_path):
    command = [sys.executable, "-m", "sb3_mc", "train", "--env", "GridWorld4x3-v0", "--timesteps", "1000000000"]
    code, _, err = interrupt_while_training([*command, "--no-progress"], tmp_path, trains_for=1.0)
    assert code == 130 and "nothing was saved (no --save)" in err and "Traceback" not in err


def test_the_random_target_policy_follows_the_seed(tmp_path):
    def table(name: str, seed: str) -> np.ndarray:
        args = ["train", "--env", "GridWorld4x3-v0", "--algo", "mc-prediction", "--policy", "random"]
        args += ["--timesteps", "3000", "--seed", seed, "--no-progress", "--save", str(tmp_path / name)]
        assert main(args) == 0
        return MonteCarloPrediction.load(tmp_path / name).values

    first, second, other = table("a", "0"), table("b", "0"), table("c", "1")
    assert np.array_equal(first, second, equal_nan=True) and not np.array_equal(first, other, equal_nan=True)


def test_file_permissions_of_new_files_follow_the_umask(tmp_path):
    old = os.umask(0o027)
    os.umask(old)  # the process's umask is read once at import; a new file gets 0o666 minus it
    path = write_text(tmp_path / "new.txt", "x")
    assert path.stat().st_mode & 0o777 == 0o666 & ~old


def test_a_model_of_another_sb3_algorithm_is_refused_naming_its_policy(tmp_path):
    PPO("MlpPolicy", "FrozenLake-v1", n_steps=64, batch_size=64, seed=0).save(tmp_path / "ppo")
    with pytest.raises(ValueError, match=r"another algorithm \(its policy is stable_baselines3\..*ActorCriticPolicy\)"):
        MonteCarloControl.load(tmp_path / "ppo")


def test_set_env_into_another_world_with_the_same_spaces_warns_once_learnt():
    other = gym.make("GridWorld-v0", rows=4, cols=3, terminals={(0, 2): 1.0})
    fresh = MonteCarloControl("TabularPolicy", "GridWorld4x3-v0", seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)
        fresh.set_env(other)  # nothing learnt yet: nothing to mismatch
    model = MonteCarloControl("TabularPolicy", "GridWorld4x3-v0", seed=0)
    model.learn(500)
    with pytest.warns(
        UserWarning, match=r"trained on a grid world of 3 rows x 4 columns .* is set to a grid world of 4"
    ):
        model.set_env(other)
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)
        model.set_env(gym.make("GridWorld-v0", rows=4, cols=3, terminals={(0, 2): 1.0}))  # the same as now


def test_a_save_that_cannot_be_written_names_the_file_asked_for_and_load_checks_the_device(tmp_path):
    model = MonteCarloControl("TabularPolicy", "GridWorld4x3-v0", seed=0)
    with pytest.raises(OSError, match=r"No such file or directory: '/proc/sb3-mc-test\.zip'"):
        model.save("/proc/sb3-mc-test")  # /proc takes no new files: the error is not about a temporary name
    model.save(tmp_path / "mc")
    with pytest.raises(ValueError, match="device must be 'cpu', 'auto' or another torch device, got 'bogus'"):
        MonteCarloControl.load(tmp_path / "mc", device="bogus")


# ------------------------------------------------------------------------- models saved by version 0.1.0
DATA = Path(__file__).parent.parent / "data"


def test_models_saved_by_version_0_1_0_load_with_their_tables_and_go_on_learning():
    # Saved at commit bcd3f48 (learn(2000) on GridWorldVecEnv(2, seed=0), seed=0), whose policies registered
    # their torch buffers under the state-dict keys (q_table, weight_table, visit_counts, greedy_actions;
    # value_table, ...): the tables come back exactly, the keys of get_parameters are unchanged, and each model
    # learns on.
    from sb3_mc import OffPolicyMonteCarloControl

    tables = np.load(DATA / "v0_1_0_tables.npz")
    control = MonteCarloControl.load(DATA / "mc_control_v0_1_0.zip", env=GridWorldVecEnv(2, seed=0))
    for got, want in ((control.q_table, "mc_q"), (control.visit_counts, "mc_n"), (control.greedy_policy, "mc_g")):
        np.testing.assert_array_equal(got, tables[want])
    np.testing.assert_array_equal(control.policy.weights, tables["mc_w"])
    assert set(control.get_parameters()["policy"]) == {"q_table", "weight_table", "visit_counts", "greedy_actions"}
    assert control.recency_in_use == 3 and control.recency_horizon_in_use == 600 * 48 / 3
    off = OffPolicyMonteCarloControl.load(DATA / "off_policy_control_v0_1_0.zip", env=GridWorldVecEnv(2, seed=0))
    np.testing.assert_array_equal(off.q_table, tables["off_q"])
    np.testing.assert_array_equal(off.cumulative_weights, tables["off_c"])
    np.testing.assert_array_equal(off.greedy_policy, tables["off_g"])
    assert off.recency == 1 and off.recency_horizon is None
    prediction = MonteCarloPrediction.load(
        DATA / "mc_prediction_v0_1_0.zip", env=GridWorldVecEnv(2, seed=0), target_policy=np.zeros(12, dtype=np.int64)
    )
    np.testing.assert_array_equal(prediction.values, tables["p_v"])
    np.testing.assert_array_equal(prediction.visit_counts, tables["p_n"])
    assert set(prediction.get_parameters()["policy"]) == {"value_table", "weight_table", "visit_counts"}
    for model in (control, off, prediction):
        before = int(model.visit_counts.sum())
        model.learn(400, reset_num_timesteps=False)
        assert model.visit_counts.sum() > before
