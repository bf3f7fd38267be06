"""RL Zoo with mc (`python -m sb3_mc.zoo`): train with evaluations and checkpoints, enjoy the last, best and a
checkpointed model, Optuna tuning, `-params`, the search space, the defaults, and the message without RL Zoo."""

import csv
import importlib.util
import re
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import pytest
import yaml
from doc_shell import run_command

import envs  # noqa: F401  (registers the grid worlds)
from sb3_mc import MonteCarloControl
from sb3_mc.zoo import INSTALL, convert_mc_params, sample_mc_params, zoo_arguments
from sb3_mc.zoo import defaults as zoo_defaults

REPO = Path(__file__).resolve().parents[1]
HAS_ZOO = importlib.util.find_spec("rl_zoo3") is not None
needs_zoo = pytest.mark.skipif(
    not HAS_ZOO, reason="rl_zoo3 is not installed: pip install 'sb3-mc[zoo]' (make test installs it, so CI runs these)"
)
RUN = Path("mc") / "GridWorld4x3-v0_1"


def zoo_run(*args: str, script: tuple[str, ...] = ("-m", "sb3_mc.zoo")) -> subprocess.CompletedProcess:
    """Run an RL Zoo command through the project's entry point, as a fresh `python` in the repository would (see
    `doc_shell.run_command`)."""
    code, out, err = run_command(["python", *script, *args], folder=str(REPO), timeout=120)
    return subprocess.CompletedProcess([sys.executable, *script, *args], code, out, err)


def zoo(*args: str, script: tuple[str, ...] = ("-m", "sb3_mc.zoo")) -> subprocess.CompletedProcess:
    """`zoo_run`, failing with its output if the command fails."""
    result = zoo_run(*args, script=script)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    return result


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> tuple[Path, subprocess.CompletedProcess]:
    """48,000 steps on 16 envs (the packaged defaults), evaluated and checkpointed every 16,000 steps."""
    folder = tmp_path_factory.mktemp("zoo")
    options = "--env envs:GridWorld4x3-v0 --seed 0 -n 48000 --eval-freq 16000 --eval-episodes 10 --save-freq 16000"
    result = zoo("train", "-f", str(folder), *options.split(), "--log-interval", "1000")
    return folder, result


@needs_zoo
def test_train_writes_the_run_rl_zoo_expects(trained):
    folder, result = trained
    run = folder / RUN
    expected = ["GridWorld4x3-v0.zip", "best_model.zip", "evaluations.npz"]
    expected += [f"rl_model_{steps}_steps.zip" for steps in (16000, 32000, 48000)]
    assert all((run / name).is_file() for name in expected), sorted(p.name for p in run.iterdir())
    assert "Eval num_timesteps=48000" in result.stdout
    args = yaml.load((run / "GridWorld4x3-v0" / "args.yml").read_text(), Loader=yaml.UnsafeLoader)
    assert args["algo"] == "mc" and args["env"] == "GridWorld4x3-v0" and args["gym_packages"] == ["envs"]
    assert args["conf_file"] == zoo_defaults.__file__
    model = MonteCarloControl.load(run / "GridWorld4x3-v0.zip")
    assert model.gamma == 0.999 and model.num_timesteps == 48000 and model.visited.sum() == 9


@needs_zoo
@pytest.mark.parametrize(
    "options, model",
    [
        ([], "GridWorld4x3-v0.zip"),
        (["--load-best"], "best_model.zip"),
        (["--load-checkpoint", "32000"], "rl_model_32000_steps.zip"),
    ],
    ids=["last", "best", "checkpoint"],
)
def test_enjoy_plays_a_trained_model(trained, options, model):
    folder, _ = trained
    env = "--env GridWorld4x3-v0 --gym-packages envs".split()
    result = zoo("enjoy", *env, "-f", str(folder), "--no-render", "-n", "300", *options)
    assert f"Loading {folder / RUN / model}" in result.stdout
    episodes = re.search(r"^(\d+) Episodes$", result.stdout, re.MULTILINE)
    mean = re.search(r"^Mean reward: (-?[\d.]+) \+/- ", result.stdout, re.MULTILINE)
    assert episodes and mean, result.stdout[-500:]
    if "--load-checkpoint" not in options:  # the checkpoint two thirds of the way in may still loop: it only plays
        assert int(episodes[1]) >= 20 and float(mean[1]) > 0.0, result.stdout[-500:]


@needs_zoo
def test_optimize_runs_trials_and_writes_the_report(tmp_path):
    options = "--env GridWorld4x3-v0 --seed 0 -optimize --n-trials 3 --n-jobs 1 -n 16000 --eval-episodes 5"
    result = zoo("train", "-f", str(tmp_path), *options.split(), "--no-optim-plots")
    assert "Number of finished trials:  3" in result.stdout
    (report,) = (tmp_path / "mc").glob("report_GridWorld4x3-v0_3-trials-16000-tpe-median_*.csv")
    rows = list(csv.DictReader(report.open()))
    assert len(rows) == 3 and {row["state"] for row in rows} <= {"COMPLETE", "PRUNED"}
    assert {"params_averaging", "params_epsilon", "params_episodes_per_update", "params_first_visit"} <= set(rows[0])


@needs_zoo
def test_params_reach_the_model_through_the_example_script(tmp_path):
    """`-params` overrides mc.yml; subprocess workers make the env from its id; train_mc.py still trains."""
    options = "--algo mc --env GridWorld4x3-v0 --gym-packages envs --conf-file examples/rl_zoo/mc.yml --seed 0"
    options += " -n 4000 --eval-freq -1 --vec-env subproc -params epsilon:0.2 n_envs:2"
    zoo("-f", str(tmp_path), *options.split(), script=("examples/rl_zoo/train_mc.py",))
    model = MonteCarloControl.load(tmp_path / RUN / "GridWorld4x3-v0.zip")
    assert model.epsilon == 0.2 and model.exploration_rate == 0.2 and model.policy.epsilon == 0.2
    assert model.n_envs == 2 and model.num_timesteps == 4000


@needs_zoo
def test_register_puts_mc_in_rl_zoos_tables():
    from rl_zoo3 import ALGOS
    from rl_zoo3.hyperparams_opt import HYPERPARAMS_CONVERTER, HYPERPARAMS_SAMPLER

    from sb3_mc.zoo import register

    register()
    register()
    assert ALGOS["mc"] is MonteCarloControl
    assert HYPERPARAMS_SAMPLER["mc"] is sample_mc_params and HYPERPARAMS_CONVERTER["mc"] is convert_mc_params


def test_sampled_hyperparameters_are_valid_and_convert_back():
    optuna = pytest.importorskip("optuna", reason="optuna comes with rl_zoo3: pip install 'sb3-mc[zoo]'")
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0))
    env = gym.make("GridWorld4x3-v0", exploring_starts=True)
    seen: dict[str, set] = {}
    for _ in range(200):
        trial = study.ask()
        kwargs = sample_mc_params(trial, 0, 16, {})
        model = MonteCarloControl("TabularPolicy", env, **kwargs)
        assert convert_mc_params(trial.params) == kwargs
        assert (model.alpha is None) == ("recency" in kwargs) and model.exploring_starts
        for key, value in kwargs.items():
            seen.setdefault(key, set()).add(value if key != "alpha" or value is None else "constant")
        study.tell(trial, 0.0)
    assert seen["alpha"] == {None, "constant"} and seen["recency"] == {0, 1, 2, 3}
    assert seen["epsilon"] == {0.0, 0.01, 0.05, 0.1, 0.2} and seen["episodes_per_update"] == {1, 4, 16, 64, None}
    assert seen["first_visit"] == {True, False}


def test_zoo_arguments_add_mc_defaults_first_and_the_bare_env_id_last():
    given = ["--env", "envs:GridWorld4x3-v0", "-f", "runs"]
    rewritten = ["--env", "GridWorld4x3-v0", "--gym-packages", "envs"]
    assert zoo_arguments("train", given) == ["--algo", "mc", "--conf-file", zoo_defaults.__file__, *given, *rewritten]
    mine = ["--env=GridWorld4x3-v0", "--gym-packages", "envs", "-conf", "my.yml"]
    assert zoo_arguments("train", mine) == ["--algo", "mc", "--conf-file", zoo_defaults.__file__, *mine]
    assert zoo_arguments("train", ["--algo", "ppo"]) == ["--algo", "mc", "--algo", "ppo"]
    assert zoo_arguments("enjoy", ["--env", "GridWorld4x3-v0"]) == "--algo mc -f logs --env GridWorld4x3-v0".split()
    assert zoo_arguments("enjoy", ["--algo", "ppo"]) == ["--algo", "mc", "--algo", "ppo"]


def test_mc_yml_holds_the_packaged_defaults():
    executed: dict = {}
    exec(Path(zoo_defaults.__file__).read_text(), executed)  # what RL Zoo does with a .py --conf-file
    assert executed["hyperparams"] == zoo_defaults.hyperparams
    assert yaml.safe_load((REPO / "examples" / "rl_zoo" / "mc.yml").read_text()) == zoo_defaults.hyperparams


def test_without_rl_zoo_the_command_says_what_to_install():
    code = "import sys; sys.modules['rl_zoo3'] = None; import sb3_mc.zoo; sys.exit(sb3_mc.zoo.main(['train']))"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, cwd=REPO)
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 1 and len(lines) == 1 and INSTALL in lines[0], result.stderr


@needs_zoo
@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["train", "--env", "GridWorld4x3-v1", "-n", "100"], "unknown env id 'GridWorld4x3-v1'"),
        (["enjoy", "--env", "GridWorld4x3-v0", "-f", "no/such/runs"], "-f no/such/runs: it holds no mc runs"),
        (["train", "--env", "GridWorld4x3-v0", "-i", "no/such/model.zip"], "-i no/such/model.zip: no such saved"),
    ],
)
def test_a_mistyped_id_or_folder_is_one_line_not_rl_zoo_s_traceback(argv, message):
    result = zoo_run(*argv)
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 2 and len(lines) == 1 and message in lines[0], result.stderr


@needs_zoo
def test_enjoy_of_a_run_that_is_not_there_lists_the_runs_that_are(tmp_path):
    (tmp_path / "mc" / "GridWorld4x3-v0_1").mkdir(parents=True)
    argv = ["enjoy", "--env", "GridWorld4x3-v0", "-f", str(tmp_path), "--exp-id", "9", "--no-render"]
    result = zoo_run(*argv)
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 2 and len(lines) == 1, result.stderr
    assert lines[0].endswith(
        f"--exp-id 9: no run {tmp_path / 'mc' / 'GridWorld4x3-v0_9'}; the runs there: GridWorld4x3-v0_1"
    )
