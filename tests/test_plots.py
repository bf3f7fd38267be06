"""Tests for `sb3_mc.plots` (PNG pictures) and the non-grid text helpers of `sb3_mc.text`."""

from __future__ import annotations

import builtins
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("matplotlib", reason="the plots need matplotlib: pip install 'sb3-mc[plots]'")

import matplotlib.image  # noqa: E402
from stable_baselines3.common.logger import configure  # noqa: E402
from stable_baselines3.common.monitor import Monitor  # noqa: E402

import envs  # noqa: E402
from sb3_mc import MonteCarloControl, plots, text  # noqa: E402
from sb3_mc.common.tabular_spaces import StateIndexer  # noqa: E402
from sb3_mc.dp import value_iteration  # noqa: E402

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def assert_png(path: Path, min_width: int = 200, min_height: int = 150) -> np.ndarray:
    """The file is a real PNG that matplotlib reads back, of a sensible size and not blank."""
    path = Path(path)
    assert path.is_file()
    assert path.read_bytes()[:8] == PNG_SIGNATURE
    image = matplotlib.image.imread(path)
    assert image.ndim == 3 and image.shape[2] in (3, 4)
    height, width = image.shape[:2]
    assert width >= min_width and height >= min_height
    assert width <= 4000 and height <= 4000
    assert np.ptp(image[..., :3]) > 0.5  # something was drawn
    return image


@pytest.fixture(scope="module")
def world() -> envs.GridWorldEnv:
    return envs.GridWorldEnv()


@pytest.fixture(scope="module")
def optimum(world: envs.GridWorldEnv):
    return value_iteration(world, gamma=1.0)


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> tuple[MonteCarloControl, Path]:
    """A tiny MonteCarloControl run on the 4x3 world, logging a real progress.csv."""
    folder = tmp_path_factory.mktemp("progress")
    model = MonteCarloControl("TabularPolicy", "GridWorld4x3-v0", seed=0)
    model.set_logger(configure(str(folder), ["csv"]))
    model.learn(20_000, log_interval=20)
    return model, folder


@pytest.fixture(scope="module")
def monitor_folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A monitor.csv written by SB3's Monitor wrapper over random episodes of the 4x3 world."""
    folder = tmp_path_factory.mktemp("monitor")
    env = Monitor(gym.make("GridWorld4x3-v0"), str(folder))
    env.reset(seed=0)
    env.action_space.seed(0)
    episodes = 0
    while episodes < 60:
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            episodes += 1
            env.reset()
    env.close()
    assert (folder / "monitor.csv").is_file()
    return folder


# --------------------------------------------------------------------------------------- grid worlds
def test_grid_heatmap_of_the_optimum(tmp_path, world, optimum):
    out = plots.save_grid_heatmap(world.layout, optimum.V, optimum.policy, tmp_path / "heat.png", title="4x3")
    assert out == tmp_path / "heat.png"
    assert_png(out)


def test_grid_heatmap_with_nan_cells_unknown_and_no_policy(tmp_path, world, optimum):
    values = optimum.V.copy()
    values[[0, 8]] = np.nan
    unknown = np.isnan(values)
    unknown[10] = True
    assert_png(plots.save_grid_heatmap(world, values, optimum.policy, tmp_path / "nan.png", unknown=unknown))
    assert_png(plots.save_grid_heatmap(world.layout, values.reshape(3, 4), path=tmp_path / "values_only.png"))
    assert_png(plots.save_grid_heatmap(world.layout, np.full(12, np.nan), path=tmp_path / "all_nan.png"))


def test_grid_heatmap_creates_parent_folders_and_accepts_str(tmp_path, world, optimum):
    out = plots.save_grid_heatmap(world.layout, optimum.V, path=str(tmp_path / "a" / "b" / "heat.png"))
    assert_png(out)


def test_grid_heatmap_of_a_larger_world(tmp_path):
    env = envs.GridWorldEnv(rows=6, cols=9, obstacles=[(1, 1), (2, 4), (4, 6)], terminals={(0, 8): 1, (5, 8): -1})
    solution = value_iteration(env, gamma=0.99)
    assert_png(plots.save_grid_heatmap(env.layout, solution.V, solution.policy, tmp_path / "big.png"))


def test_grid_comparison_of_a_trained_model(tmp_path, world, optimum, trained):
    model, _ = trained
    policy = model.greedy_policy
    learned = model.q_table[np.arange(model.n_states), policy].astype(float)
    learned[model.visit_counts.sum(axis=1) == 0] = np.nan
    out = plots.save_grid_comparison(
        world.layout, learned, policy, optimum.V, optimum.policy, tmp_path / "cmp.png", title="MC vs DP"
    )
    image = assert_png(out)
    assert image.shape[1] > image.shape[0]  # two panels side by side
    assert_png(plots.save_grid_comparison(world.layout, learned, None, optimum.V, optimum.policy, tmp_path / "p.png"))


def test_grid_comparison_marks_neither_action_of_a_tie(tmp_path):
    open_3x3 = envs.GridWorldEnv(rows=3, cols=3, obstacles=[], terminals={(0, 2): 1.0}, start=(2, 0))
    solution = value_iteration(open_3x3, gamma=1.0)
    policy = solution.policy.copy()
    policy[[4, 6]] = 1  # right in (1, 1) and (2, 0), which tie with dynamic programming's up
    policy[0] = 2  # down in (0, 0): not optimal
    layout = open_3x3.layout
    by_q = plots._mistakes(layout, policy, solution.policy, solution.Q)
    assert list(np.flatnonzero(by_q)) == [0]
    assert list(np.flatnonzero(plots._mistakes(layout, policy, solution.policy, None))) == [0, 4, 6]
    out = plots.save_grid_comparison(
        layout, solution.V, policy, solution.V, solution.policy, tmp_path / "tie.png", optimal_q=solution.Q
    )
    assert_png(out)
    with pytest.raises(ValueError, match=r"optimal_q must have shape \(9, 4\) for this grid, got \(9, 3\)"):
        plots.save_grid_comparison(
            layout, solution.V, policy, solution.V, None, tmp_path / "bad.png", optimal_q=solution.Q[:, :3]
        )
    assert not (tmp_path / "bad.png").exists()


def test_a_grid_too_large_for_text_in_its_cells_is_drawn_compactly(tmp_path):
    wide = envs.GridWorldEnv(rows=3, cols=60, obstacles=[], terminals={(0, 59): 1.0}, start=(2, 0))
    solution = value_iteration(wide, gamma=0.99)
    policy = solution.policy.copy()
    free = wide.layout.start_states
    policy[free[:5]] = (solution.policy[free[:5]] + 2) % 4  # the opposite move: not optimal
    mistakes = plots._mistakes(wide.layout, policy, solution.policy, solution.Q)
    fig = plots._figure(8, 2)
    ax = fig.add_subplot()
    norm = plots._grid_norm(wide.layout, solution.V)
    differ = plots._draw_grid(ax, wide.layout, solution.V, policy, None, norm, None, mistakes=mistakes)
    assert differ == 5
    (quiver,) = [c for c in ax.collections if type(c).__name__ == "Quiver"]  # all arrows as one artist
    assert quiver.N == free.size
    blue = matplotlib.colors.to_rgba(plots._DIFF_COLOR)
    assert sum(tuple(rgba) == blue for rgba in quiver.get_facecolors()) == 5
    assert [t.get_text() for t in ax.texts] == ["+1"]  # no value in every cell, only the terminal's reward
    unknown = solution.V.copy()
    unknown[free[0]] = np.nan
    ax = plots._figure(8, 2).add_subplot()
    plots._draw_grid(ax, wide.layout, unknown, policy, None, norm, None, mistakes=mistakes)
    assert ax.get_xlabel().startswith("white: no estimate")  # a compact cell is left white, not hatched
    assert_png(plots.save_grid_heatmap(wide.layout, solution.V, policy, tmp_path / "wide.png"), min_height=50)


@pytest.mark.parametrize(
    ("values", "policy", "match"),
    [
        (np.zeros(11), None, r"values must have shape \(12,\)"),
        (np.zeros((4, 3)), None, "values must have shape"),
        (np.zeros(12), np.zeros(5, dtype=int), "policy must have shape"),
        (np.zeros(12), np.full(12, 4), "policy must hold actions"),
        (np.zeros(12), np.full(12, 0.5), "policy must hold actions"),
    ],
)
def test_grid_heatmap_rejects_bad_shapes(tmp_path, world, values, policy, match):
    with pytest.raises(ValueError, match=match):
        plots.save_grid_heatmap(world.layout, values, policy, tmp_path / "bad.png")
    assert not (tmp_path / "bad.png").exists()


def test_grid_functions_reject_non_grid_input(tmp_path, optimum):
    with pytest.raises(ValueError, match="GridLayout"):
        plots.save_grid_heatmap(gym.make("FrozenLake-v1"), np.zeros(16), path=tmp_path / "x.png")
    with pytest.raises(ValueError, match="optimal_values must have shape"):
        plots.save_grid_comparison(envs.GridWorldEnv().layout, optimum.V, None, np.zeros(3), None, tmp_path / "x.png")


def test_text_pictures_take_a_layout_a_grid_world_env_or_a_vec_env_of_them(optimum):
    world = envs.GridWorldEnv()
    by_layout = text.utilities(world.layout, optimum.V, 1.0)
    for given in (world, gym.make("GridWorld4x3-v0"), envs.GridWorldVecEnv(2)):
        np.testing.assert_array_equal(text.utilities(given, optimum.V, 1.0), by_layout)
        assert text.value_picture(given, by_layout) == text.value_picture(world.layout, by_layout)
        assert text.policy_picture(given, optimum.policy) == text.policy_picture(world.layout, optimum.policy)
    for wrong in (gym.make("FrozenLake-v1"), None, "GridWorld4x3-v0"):
        with pytest.raises(TypeError, match="expected a GridLayout, a grid-world env .* or a VecEnv of grid worlds"):
            text.utilities(wrong, np.zeros(12), 1.0)
        with pytest.raises(TypeError, match="GridLayout"):
            text.policy_picture(wrong, np.zeros(12, dtype=int))


def test_grid_heatmap_needs_a_path(world, optimum):
    with pytest.raises(TypeError, match="path"):
        plots.save_grid_heatmap(world.layout, optimum.V)


# ---------------------------------------------------------------------------------- learning curves
def test_learning_curves_from_progress_csv(tmp_path, trained):
    _, folder = trained
    header = (folder / "progress.csv").read_text().splitlines()[0].split(",")
    assert {"rollout/ep_rew_mean", "rollout/ep_len_mean", "time/total_timesteps"} <= set(header)
    from_file = plots.save_learning_curves(folder / "progress.csv", tmp_path / "file.png", title="MC on 4x3")
    image = assert_png(from_file)
    assert image.shape[0] > 400  # two panels
    assert_png(plots.save_learning_curves(folder, tmp_path / "folder.png"))


def test_learning_curves_from_monitor_csv(tmp_path, monitor_folder):
    assert (monitor_folder / "monitor.csv").read_text().startswith("#{")
    assert_png(plots.save_learning_curves(monitor_folder / "monitor.csv", tmp_path / "monitor.png"))
    assert_png(plots.save_learning_curves(str(monitor_folder), tmp_path / "monitor_folder.png"))


def test_learning_curves_merge_several_monitor_files(tmp_path, monitor_folder):
    lines = (monitor_folder / "monitor.csv").read_text()
    for i in range(2):
        (tmp_path / f"{i}.monitor.csv").write_text(lines)
    assert_png(plots.save_learning_curves(tmp_path, tmp_path / "merged.png"))


def test_learning_curves_accept_the_monitor_filename(tmp_path, monitor_folder):
    (tmp_path / "run.monitor.csv").write_text((monitor_folder / "monitor.csv").read_text())
    assert_png(plots.save_learning_curves(tmp_path / "run", tmp_path / "run.png"))  # as given to Monitor(env, ...)


def test_learning_curves_with_only_returns(tmp_path):
    csv_path = tmp_path / "progress.csv"
    csv_path.write_text("time/total_timesteps,rollout/ep_rew_mean\n100,-1.0\n200,\n300,0.5\n")
    assert_png(plots.save_learning_curves(csv_path, tmp_path / "returns.png"))


def test_learning_curves_errors(tmp_path):
    with pytest.raises(ValueError, match="no such file or folder"):
        plots.save_learning_curves(tmp_path / "missing.csv", tmp_path / "x.png")
    with pytest.raises(ValueError, match="neither a progress.csv nor"):
        plots.save_learning_curves(tmp_path, tmp_path / "x.png")
    unknown = tmp_path / "other.csv"
    unknown.write_text("train/loss,time/fps\n0.5,100\n0.4,120\n")
    with pytest.raises(ValueError, match="no learning-curve data"):
        plots.save_learning_curves(unknown, tmp_path / "x.png")
    empty_columns = tmp_path / "empty.csv"
    empty_columns.write_text("rollout/ep_rew_mean,time/total_timesteps\n,100\n")
    with pytest.raises(ValueError, match="no learning-curve data"):
        plots.save_learning_curves(empty_columns, tmp_path / "x.png")
    no_episodes = tmp_path / "fresh.monitor.csv"
    no_episodes.write_text('#{"t_start": 1.0, "env_id": "x"}\nr,l,t\n')
    with pytest.raises(ValueError, match="no finished episodes"):
        plots.save_learning_curves(no_episodes, tmp_path / "x.png")
    assert not (tmp_path / "x.png").exists()


# ---------------------------------------------------------------------------------------- Blackjack
def stick_at_20_policy() -> np.ndarray:
    """Stick (0) on a player sum of 20 or 21, else hit (1), as in Sutton & Barto Example 5.1."""
    states = np.arange(text.BLACKJACK_STATES)
    player_sum = states // 22
    return np.where(player_sum >= 20, 0, 1)


def test_blackjack_index_matches_the_state_indexer():
    indexer = StateIndexer(gym.make("Blackjack-v1").observation_space)
    for obs in [(14, 5, 0), (21, 1, 1), (12, 10, 0), (0, 0, 0), (31, 10, 1)]:
        assert text.blackjack_index(*obs) == indexer.index(obs)[0].item()


def test_blackjack_policy_plot(tmp_path):
    policy = stick_at_20_policy()
    image = assert_png(plots.save_blackjack_policy(policy, tmp_path / "policy.png", title="stick at 20"))
    values = np.random.default_rng(0).uniform(-1, 1, text.BLACKJACK_STATES)
    values[: 13 * 22] = np.nan
    with_values = assert_png(plots.save_blackjack_policy(policy, tmp_path / "values.png", values=values))
    assert with_values.shape[0] > image.shape[0]  # two more panels below
    assert_png(plots.save_blackjack_policy(policy, tmp_path / "nan.png", values=np.full(704, np.nan)))


def test_blackjack_policy_plot_errors(tmp_path):
    with pytest.raises(ValueError, match=r"shape \(704,\)"):
        plots.save_blackjack_policy(np.zeros(16, dtype=int), tmp_path / "x.png")
    with pytest.raises(ValueError, match=r"values must have shape \(704,\)"):
        plots.save_blackjack_policy(stick_at_20_policy(), tmp_path / "x.png", values=np.zeros(10))
    with pytest.raises(ValueError, match="0 \\(stick\\) and 1 \\(hit\\)"):
        plots.save_blackjack_policy(np.full(704, 2), tmp_path / "x.png")


# ------------------------------------------------------------------------------------ value tables
def test_value_table_plot(tmp_path):
    values = np.linspace(-1, 1, 16)
    values[[5, 7, 11, 12, 15]] = np.nan
    assert_png(plots.save_value_table_plot(values, tmp_path / "frozen.png", title="FrozenLake-v1"))
    many = np.sin(np.arange(500) / 20.0)
    many[100:150] = np.nan
    assert_png(plots.save_value_table_plot(many, tmp_path / "taxi.png"))
    assert_png(plots.save_value_table_plot(np.full(5, np.nan), tmp_path / "none.png"))


def test_value_table_plot_errors(tmp_path):
    with pytest.raises(ValueError, match="q.max"):
        plots.save_value_table_plot(np.zeros((16, 4)), tmp_path / "x.png")
    with pytest.raises(ValueError, match="non-empty 1-D"):
        plots.save_value_table_plot(np.zeros(0), tmp_path / "x.png")


# ---------------------------------------------------------------------------------------- no matplotlib
def test_missing_matplotlib_says_how_to_install(tmp_path, monkeypatch, world, optimum):
    real_import = builtins.__import__

    def no_matplotlib(name, *args, **kwargs):
        if name == "matplotlib" or name.startswith("matplotlib."):
            raise ImportError("No module named 'matplotlib'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_matplotlib)
    with pytest.raises(ImportError, match=r"pip install 'sb3-mc\[plots\]'"):
        plots.save_grid_heatmap(world.layout, optimum.V, path=tmp_path / "x.png")


def test_plots_do_not_touch_pyplot(tmp_path, world, optimum):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # e.g. "FigureCanvasAgg is non-interactive" or too many open figures
        plots.save_grid_heatmap(world.layout, optimum.V, optimum.policy, tmp_path / "quiet.png")
    import sys

    if "matplotlib.pyplot" in sys.modules:
        assert sys.modules["matplotlib.pyplot"].get_fignums() == []


# ---------------------------------------------------------------------------------------------- text
def test_state_table_of_a_discrete_space():
    indexer = StateIndexer(gym.spaces.Discrete(4))
    values = np.array([0.5, np.nan, -1.25, 2.0])
    policy = np.array([1, 0, 2, 0])
    counts = np.array([3, 0, 12, 1])
    names = ["LEFT", "RIGHT", "DOWN", "UP"]
    assert text.state_table(indexer, values, policy, names, counts) == "\n".join(
        [
            "state  action    value  visits",
            "-----  ------  -------  ------",
            "0      RIGHT    0.5000       3",
            "2      DOWN    -1.2500      12",
            "3      LEFT     2.0000       1",
        ]
    )
    everything = text.state_table(indexer, values, only_visited=False, digits=2)
    assert everything == "\n".join(
        [
            "state  value",
            "-----  -----",
            "0       0.50",
            "1          -",
            "2      -1.25",
            "3       2.00",
            "(- : no estimate, the state was never visited)",
        ]
    )


def test_state_table_of_blackjack_observations():
    indexer = StateIndexer(gym.make("Blackjack-v1").observation_space)
    values = np.full(704, np.nan)
    counts = np.zeros((704, 2), dtype=np.int64)
    for obs, v, n in [((14, 5, 0), -0.25, (3, 4)), ((20, 10, 1), 0.5, (9, 0)), ((21, 1, 0), 0.75, (1, 1))]:
        values[text.blackjack_index(*obs)] = v
        counts[text.blackjack_index(*obs)] = n
    table = text.state_table(indexer, values, stick_at_20_policy(), ["stick", "hit"], counts)
    assert table == "\n".join(
        [
            "state        action    value  visits",
            "-----------  ------  -------  ------",
            "(14, 5, 0)   hit     -0.2500       7",
            "(20, 10, 1)  stick    0.5000       9",
            "(21, 1, 0)   stick    0.7500       2",
        ]
    )
    assert text.state_table(indexer, values, max_rows=1) == "\n".join(
        [
            "state         value",
            "----------  -------",
            "(14, 5, 0)  -0.2500",
            "... 2 more states not shown",
        ]
    )


def test_state_table_of_a_multidiscrete_space_and_nothing_visited():
    indexer = StateIndexer(gym.spaces.MultiDiscrete([2, 3]))
    values = np.arange(6, dtype=float)
    assert text.state_table(indexer, values, max_rows=2, digits=1).splitlines()[2:] == [
        "[0, 0]    0.0",
        "[0, 1]    1.0",
        "... 4 more states not shown",
    ]
    empty = text.state_table(indexer, np.full(6, np.nan), counts=np.zeros(6, dtype=int))
    assert empty.splitlines()[-1] == "(no visited states)"


def test_state_table_errors():
    indexer = StateIndexer(gym.spaces.Discrete(4))
    with pytest.raises(ValueError, match=r"values must have shape \(4,\)"):
        text.state_table(indexer, np.zeros(5))
    with pytest.raises(ValueError, match="policy must have shape"):
        text.state_table(indexer, np.zeros(4), policy=np.zeros(3, dtype=int))
    with pytest.raises(ValueError, match="outside 0..1"):
        text.state_table(indexer, np.zeros(4), policy=np.array([0, 1, 2, 0]), action_names=["a", "b"])
    with pytest.raises(ValueError, match="counts must have shape"):
        text.state_table(indexer, np.zeros(4), counts=np.zeros(7))
    with pytest.raises(ValueError, match="max_rows"):
        text.state_table(indexer, np.zeros(4), max_rows=0)


def test_blackjack_policy_text_of_stick_at_20():
    picture = text.blackjack_policy_text(stick_at_20_policy())
    stick = " ".join(["S"] * 10)
    hit = " ".join(["H"] * 10)
    header = "sum  A  2  3  4  5  6  7  8  9 10"
    rows = [f" 21  {stick.replace(' ', '  ')}", f" 20  {stick.replace(' ', '  ')}"]
    rows += [f" {total}  {hit.replace(' ', '  ')}" for total in range(19, 11, -1)]
    block = [header, *rows]
    assert picture == "\n".join(["usable ace", *block, "", "no usable ace", *block])
    assert picture.splitlines()[2] == " 21  S  S  S  S  S  S  S  S  S  S"
    assert picture.splitlines()[4] == " 19  H  H  H  H  H  H  H  H  H  H"


def test_blackjack_policy_text_reads_the_right_states():
    policy = np.ones(704, dtype=int)
    policy[text.blackjack_index(13, 1, 1)] = 0  # usable ace, sum 13, dealer ace
    policy[text.blackjack_index(17, 10, 0)] = 0  # no usable ace, sum 17, dealer 10
    lines = text.blackjack_policy_text(policy).splitlines()
    assert lines[0] == "usable ace" and lines[13] == "no usable ace"
    assert lines[10] == " 13  S  H  H  H  H  H  H  H  H  H"
    assert lines[19] == " 17  H  H  H  H  H  H  H  H  H  S"
    assert sum(line.count("S") for line in lines[2:12]) == 1
    assert sum(line.count("S") for line in lines[15:]) == 1


def test_blackjack_policy_text_errors():
    with pytest.raises(ValueError, match=r"shape \(704,\)"):
        text.blackjack_policy_text(np.zeros(10, dtype=int))
    with pytest.raises(ValueError, match="0 \\(stick\\) and 1 \\(hit\\)"):
        text.blackjack_policy_text(np.full(704, 3))
