"""`sb3-mc compare` once its options are parsed: check every input, run the runs, write the outputs."""

from __future__ import annotations

import argparse
import dataclasses
import sys
import warnings
from pathlib import Path
from typing import Any

from sb3_mc.cli.compare import backends, report
from sb3_mc.cli.compare.algorithms import algorithm, check_action_space, load_class, normalise_name
from sb3_mc.cli.compare.config import check_config, load_config, merge_config, used_config
from sb3_mc.cli.compare.evaluation import Evaluator
from sb3_mc.cli.compare.out_folder import Earlier, Outputs, earlier_runs, entries, not_empty_message, out_mode
from sb3_mc.cli.compare.runs import RunResult, RunSpec, make_model, make_training_env
from sb3_mc.cli.shared import (
    CliError,
    check_env_id,
    error_text,
    import_packages,
    kwargs_text,
    merge_packages,
    output_dir,
    parse_env_kwargs,
)
from sb3_mc.common.atomic import write_text

__all__ = ["run_compare_command"]

OUT_FILES = ("runs.csv", "curves.png", report.PROFILES_FILE, "summary.md", report.SETTINGS_FILE)
MAX_RUNS = 10_000  # algorithms x seeds
MAX_CHECKPOINTS = 10_000  # checkpoints of one run (timesteps / eval-every)


def _check_algos(algos: list[str]) -> list[str]:
    """The algorithms' names, each once (known names in lower case), after checking that each can be loaded.

    An unknown name, a module:Class that cannot be imported or is no `BaseAlgorithm`, an algorithm compare
    cannot judge (maskableppo) and an sb3-contrib one without sb3-contrib installed are one-line CliErrors.
    """
    chosen: list[str] = []
    for algo in algos:
        name = normalise_name(algo)
        load_class(algorithm(name))
        if name not in chosen:
            chosen.append(name)
    return chosen


def _check_action_spaces(algos: list[str], env_id: str, env_kwargs: dict[str, Any]) -> None:
    """A CliError for an algorithm that cannot act in the env's action space (sac, td3, ... on Discrete actions)."""
    import gymnasium as gym

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        probe = gym.make(env_id, **env_kwargs)
    try:
        for name in algos:
            check_action_space(algorithm(name), probe.action_space, env_id)
    finally:
        probe.close()


def _evaluator(env_id: str, env_kwargs: dict[str, Any], gamma: float, eval_episodes: int) -> Evaluator:
    """The parent's evaluator: checks that the env is tabular and gives the optimum for the summary."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            return Evaluator(env_id, env_kwargs, gamma, eval_episodes, eval_seed=0)
    except (TypeError, ValueError) as error:
        raise CliError(f"cannot compare on {env_id}: {error_text(error)}") from None
    except Exception as error:  # whatever the env's constructor raises for these kwargs
        given = f" with --env-kwargs {kwargs_text(env_kwargs)}" if env_kwargs else ""
        raise CliError(f"cannot make {env_id}{given}: {error_text(error)}") from None


def _check_budget(timesteps: int, eval_every: int, runs: int) -> None:
    """Checkpoints within the budget and not too many of them; not more runs than a comparison can hold."""
    if eval_every > timesteps:
        raise CliError(
            f"--eval-every {eval_every:,} is more than --timesteps {timesteps:,}; allowed: 1 to {timesteps:,}"
        )
    checkpoints = -(-timesteps // eval_every)
    if checkpoints > MAX_CHECKPOINTS:
        raise CliError(
            f"--eval-every {eval_every:,} gives {checkpoints:,} checkpoints per run of {timesteps:,} steps; allowed: "
            f"at most {MAX_CHECKPOINTS:,} (--eval-every {-(-timesteps // MAX_CHECKPOINTS):,} or more)"
        )
    if runs > MAX_RUNS:
        raise CliError(f"{runs:,} runs (algorithms x --seeds) are too many; allowed: at most {MAX_RUNS:,}")


def _check_runs_can_start(specs: list[RunSpec]) -> None:
    """Build the training envs and the model of the first run of each algorithm, then drop them.

    So a config the constructors refuse, or more envs than fit, is a CliError before any run starts (a run that
    crashes while it trains is still reported with the others).
    """
    firsts: dict[str, RunSpec] = {}
    for spec in specs:
        firsts.setdefault(spec.algo, spec)
    for spec in firsts.values():
        option = f"config {spec.algo}.n_envs"
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # as the runs and the evaluator do
            try:
                env = make_training_env(spec, option)
            except CliError:
                raise
            except Exception as error:
                raise CliError(
                    f"cannot make the {spec.n_envs:,} training envs of {spec.algo} ({option}): {error_text(error)}"
                ) from None
            try:
                make_model(spec, env)
            except CliError:
                raise
            except AssertionError as error:  # SB3's check of the action space, for a module:Class algorithm
                text = error_text(error)
                if "only supports" not in text:
                    raise CliError(
                        f"config {spec.algo}: its settings are refused when the model is made: {text}"
                    ) from None
                raise CliError(f"{spec.algo} cannot run on {spec.env_id}: {text}") from None
            except Exception as error:
                raise CliError(
                    f"config {spec.algo}: its settings are refused when the model is made: {error_text(error)}"
                ) from None
            finally:
                env.close()


def run_compare_command(args: argparse.Namespace) -> int:
    """Run the comparison described by parsed `compare` arguments; 0 if every run finished, 1 if some failed.

    Raises sb3_mc.cli.shared.CliError for bad input, all of it found before any run starts and before --out is
    made or written: an --out that cannot be written, or that holds files without --overwrite or --resume (or
    an earlier comparison --resume cannot continue), an unknown algorithm, env or gym package, an algorithm that
    cannot act in the env's action space or whose package is missing, a non-tabular env, a bad config (also one
    that the models' constructors refuse), a budget or a number of runs out of bounds.
    """
    mode = out_mode(args)
    out = output_dir(args.out, "--out", OUT_FILES)
    earlier_files = entries(out, args.out)
    if earlier_files and mode == "fresh":
        raise CliError(not_empty_message(args.out, earlier_files))
    algos = _check_algos(list(args.algos))
    if args.ray_address and args.backend != "ray":
        raise CliError("--ray-address needs --backend ray")
    gym_packages = merge_packages(args.gym_packages)
    import_packages(gym_packages)
    check_env_id(args.env)
    env_kwargs = parse_env_kwargs(args.env_kwargs)
    config = merge_config(load_config(args.config), algos)
    gamma = check_config(config, algos)
    timesteps = int(args.timesteps)
    eval_every = int(args.eval_every) if args.eval_every else max(1, timesteps // 20)
    _check_budget(timesteps, eval_every, len(algos) * args.seeds)
    settings = report.Settings(
        env_id=args.env,
        env_kwargs=env_kwargs,
        gym_packages=gym_packages,
        algos=algos,
        seeds=list(range(args.seeds)),
        timesteps=timesteps,
        eval_every=eval_every,
        eval_episodes=int(args.eval_episodes),
        backend=args.backend + (f" ({args.ray_address})" if args.ray_address else ""),
        workers=None,
        config=used_config(config, algos),
        config_file=args.config,
    )
    earlier = earlier_runs(out, report.settings_record(settings)) if mode == "resume" else Earlier()
    if args.backend == "ray":
        backends.import_ray()
    evaluator = _evaluator(args.env, env_kwargs, gamma, args.eval_episodes)
    has_model = evaluator.has_model
    optimal_value = float(evaluator.optimal_value) if has_model else None
    evaluator.close()
    _check_action_spaces(algos, args.env, env_kwargs)

    specs = [
        RunSpec(
            algo=algo,
            seed=seed,
            env_id=args.env,
            env_kwargs=env_kwargs,
            timesteps=timesteps,
            eval_every=eval_every,
            eval_episodes=int(args.eval_episodes),
            gamma=gamma,
            settings=dict(config[algo]),
            gym_packages=tuple(gym_packages),
        )
        for algo in algos
        for seed in settings.seeds
        if (algo, seed) not in earlier.done
    ]
    if specs:
        _check_runs_can_start(specs)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise CliError(f"cannot create --out {args.out}: {error_text(error)}") from None
    workers = args.workers
    if args.backend == "local" and (specs or not workers):  # a resume with nothing to run keeps --workers as given
        workers = min(workers or backends.default_workers(len(specs)), max(len(specs), 1))
    settings = dataclasses.replace(settings, **earlier.joined(settings), workers=workers, optimal_value=optimal_value)
    _announce(out, settings, earlier, specs, args.backend)
    outputs = Outputs(out, settings, earlier.rows)
    failures, interrupted = _run(specs, outputs, args, workers)
    if interrupted and not outputs.writer.added and earlier_files:
        print(f"interrupted before a run finished: {out} is left as it was", file=sys.stderr)
        raise KeyboardInterrupt
    _write_outputs(out, settings, outputs, failures, interrupted, has_model)
    if interrupted:
        raise KeyboardInterrupt
    return 1 if failures else 0


# -------------------------------------------------------------------------------------------- runs
def _announce(out: Path, settings: report.Settings, earlier: Earlier, specs: list[RunSpec], backend: str) -> None:
    """One line on stderr: what runs, where (and what --resume keeps)."""
    if earlier.record is not None:
        redo = ", ".join(f"{algo} seed {seed}" for algo, seed in sorted(earlier.redo))
        dropped = f"; dropping the rows of the unfinished runs {redo}" if redo else ""
        print(f"resuming {out}: {len(earlier.done)} finished runs in runs.csv are kept{dropped}", file=sys.stderr)
    if not specs:
        print(f"nothing to run: rebuilding curves.png, profiles.png and summary.md in {out}", file=sys.stderr)
        return
    workers = settings.workers
    where = f"{workers} worker{'s' if workers != 1 else ''}" if workers else "all cores"
    print(
        f"comparing {', '.join(dict.fromkeys(spec.algo for spec in specs))} on {settings.env_id}: {len(specs)} "
        f"run{'s' if len(specs) != 1 else ''} of {settings.timesteps:,} steps ({backend}, {where}) -> {out}",
        file=sys.stderr,
    )


def _run(
    specs: list[RunSpec], outputs: Outputs, args: argparse.Namespace, workers: int | None
) -> tuple[list[RunResult], bool]:
    """Run the specs, writing each finished run's rows at once; (the failed runs, whether Ctrl-C stopped it).

    Other exceptions (a write that fails) propagate: the files written so far are whole.
    """
    failures: list[RunResult] = []
    progress = _progress(len(specs), disable=args.no_progress)

    def on_result(result: RunResult) -> None:
        if result.error is not None:
            failures.append(result)
            progress.write(f"{result.algo} seed {result.seed} failed: {result.error}", file=sys.stderr)
        else:
            outputs.add(result.rows)
        progress.set_postfix_str(f"{result.algo} seed {result.seed} {'failed' if result.error else 'done'}")
        progress.update(1)

    try:
        if specs:
            backends.run_all(specs, on_result, backend=args.backend, workers=workers, ray_address=args.ray_address)
    except KeyboardInterrupt:
        return failures, True
    finally:
        progress.close()
    return failures, False


def _write_outputs(
    out: Path,
    settings: report.Settings,
    outputs: Outputs,
    failures: list[RunResult],
    interrupted: bool,
    has_model: bool,
) -> None:
    """runs.csv, settings.json, curves.png, profiles.png and summary.md from all the rows, each replaced atomically."""
    rows = outputs.writer.rows
    notes = []
    if interrupted:
        finished = len({(row["algo"], row["seed"]) for row in rows})
        total = len(settings.algos) * len(settings.seeds)
        notes.append(f"**Interrupted**: {finished} of {total} runs had finished; the others are missing.")
    outputs.save()
    try:
        if rows:
            report.save_curves(rows, settings.algos, out / "curves.png", title=settings.env_id, has_model=has_model)
        else:
            for picture in ("curves.png", report.PROFILES_FILE):  # an earlier comparison's, which --overwrite replaces
                (out / picture).unlink(missing_ok=True)
            notes.append("No run finished, so there is no curves.png or profiles.png.")
    except ImportError:
        notes.append(
            "curves.png and profiles.png were not written: they need matplotlib (pip install 'sb3-mc[plots]')."
        )
    text = report.summary_markdown(settings, rows, failures, has_model=has_model, notes=notes)
    write_text(out / "summary.md", text)
    print(text)
    print(
        f"wrote {out / 'runs.csv'}, {out / 'curves.png'}, {out / report.PROFILES_FILE} and {out / 'summary.md'}",
        file=sys.stderr,
    )


class _NoProgress:
    def write(self, text: str, file: Any = None) -> None:
        print(text, file=file or sys.stderr)

    def set_postfix_str(self, text: str) -> None:
        pass

    def update(self, n: int = 1) -> None:
        pass

    def close(self) -> None:
        pass


def _progress(total: int, disable: bool) -> Any:
    """A tqdm bar over the runs (or a `_NoProgress` stand-in without tqdm / with --no-progress); tqdm is untyped."""
    if disable:
        return _NoProgress()
    try:
        from tqdm import tqdm
    except ImportError:
        return _NoProgress()
    return tqdm(total=total, desc="runs", unit="run", file=sys.stderr, dynamic_ncols=True)
