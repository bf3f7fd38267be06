"""Running the runs of a comparison: in this process, in a local process pool, or as Ray tasks.

Every backend calls `on_result(result)` in the calling process as soon as a run finishes (in completion
order), so the caller can write its rows at once. A run that raises inside `run_one` comes back as a
`RunResult` with `error` set; so does a lost Ray task, and a local run whose worker process died twice (the
local pool is rebuilt after a death and the run retried once; the other runs go on).
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import sys
import time
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from multiprocessing.process import BaseProcess
from typing import Any

from sb3_mc.cli.compare.runs import RunResult, RunSpec, configure_worker, run_one
from sb3_mc.cli.shared import CliError

__all__ = ["BACKENDS", "RAY_HINT", "default_workers", "run_all"]

BACKENDS = ("local", "ray")
RAY_HINT = "pip install 'sb3-mc[ray]'"

OnResult = Callable[[RunResult], None]
STOP_GRACE_S = 2.0  # after Ctrl-C: seconds the terminated workers get before they are killed
PRELOAD = ("torch", "stable_baselines3", "sb3_mc.cli.compare.runs")  # what the fork server imports once
WORKER_RETRIES = 1  # times a run whose worker process died is run again before it is reported failed


def default_workers(n_runs: int) -> int:
    """min(CPU cores, runs), at least 1."""
    return max(1, min(os.cpu_count() or 1, n_runs))


def _failed(spec: RunSpec, error: BaseException) -> RunResult:
    text = str(error).strip().splitlines()[0] if str(error).strip() else ""
    return RunResult(spec.algo, spec.seed, error=f"{type(error).__name__}: {text}" if text else type(error).__name__)


def run_serial(specs: Sequence[RunSpec], on_result: OnResult) -> None:
    """One run after the other, in this process (what `--workers 1` does)."""
    for spec in specs:
        on_result(run_one(spec))


def worker_context() -> Any:
    """How the local workers start: forked from a fork server, else (Windows) spawned.

    Both give clean processes: the fork server is a fresh interpreter that imports torch, Stable-Baselines3 and
    the runs' code once (`PRELOAD`) and runs nothing, so its forks hold no thread pools and none of this
    process's state, and a worker starts in milliseconds instead of importing torch anew (about 2 s of CPU
    each, again for every worker of a pool rebuilt after a death). The workers are its children, not this
    process's; it exits when this process does.
    """
    if "forkserver" not in multiprocessing.get_all_start_methods():
        return multiprocessing.get_context("spawn")
    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload(list(PRELOAD))  # read when the server starts: the first pool of this process
    return context


def run_local(specs: Sequence[RunSpec], workers: int, on_result: OnResult) -> None:
    """A `ProcessPoolExecutor` of `workers` processes (one torch thread each), started by `worker_context`.

    The workers ignore Ctrl-C (a terminal sends it to the whole process group): this process handles it, by
    terminating them (`_stop_workers`) and re-raising KeyboardInterrupt, so that it exits within seconds.

    A worker that dies (SIGKILL from the out-of-memory killer, a crash) breaks the whole pool, and every run
    not finished fails with BrokenProcessPool. Then the pool is rebuilt and those runs go on in it: the ones
    that were waiting, or running in the workers the pool terminated, as they were; the run the dead worker
    held is run `WORKER_RETRIES` more time(s), and is reported failed only if its worker dies again.
    """
    context = worker_context()
    started = context.RawArray("q", len(specs))  # the pid of the worker that started each run (0: none yet)
    processes: dict[int, BaseProcess] = {}  # every worker of every pool, for Ctrl-C
    deaths: list[list[str]] = [[] for _ in specs]  # how the workers running each run died
    todo = list(range(len(specs)))
    executor: ProcessPoolExecutor | None = None
    try:
        while todo:
            executor = ProcessPoolExecutor(
                max_workers=min(workers, len(todo)), mp_context=context, initializer=_init_worker, initargs=(started,)
            )
            futures: dict[Future, int] = {}
            pool: dict[int, BaseProcess] = {}
            for index in todo:
                started[index] = 0
                futures[executor.submit(_run_in_worker, index, specs[index])] = index
                pool.update(_pool_processes(executor))  # the pool starts a process per submit, up to `workers`
                processes.update(pool)
            broken = _run_pool(specs, futures, on_result)
            pool.update(_pool_processes(executor))
            executor.shutdown(wait=True)  # a broken pool's processes are joined: their exit codes are final
            todo = _after_break(specs, broken, started, pool, deaths, on_result) if broken else []
    except BaseException:  # KeyboardInterrupt: stop the runs in progress, drop the queue
        if executor is not None:
            processes.update(_pool_processes(executor))
        _stop_workers(list(processes.values()))
        if executor is not None:
            executor.shutdown(wait=False, cancel_futures=True)
        raise


def _run_pool(specs: Sequence[RunSpec], futures: dict[Future, int], on_result: OnResult) -> list[int]:
    """Hand each result to `on_result` as it comes; the runs lost to a broken pool (spec indices) are returned."""
    broken: list[int] = []
    pending = set(futures)
    while pending:
        done, pending = wait(pending, return_when=FIRST_COMPLETED)
        for future in sorted(done, key=futures.__getitem__):
            index = futures[future]
            try:
                result = future.result()
            except BrokenProcessPool:  # a worker died: this run is run again or reported by `_after_break`
                broken.append(index)
                continue
            except Exception as error:  # the result did not pickle
                result = _failed(specs[index], error)
            on_result(result)
    return broken


def _after_break(
    specs: Sequence[RunSpec],
    broken: list[int],
    started: Any,
    pool: dict[int, BaseProcess],
    deaths: list[list[str]],
    on_result: OnResult,
) -> list[int]:
    """The runs a broken pool lost that go on in a new one; those whose worker died once too often are reported.

    The dead worker is the one that did not end by the pool's own SIGTERM (sent to the others when it broke);
    the runs started in it are charged a death. If none can be told apart (the dead one was sent SIGTERM too, or
    died while it held no run), every lost run is charged, so that a pool that keeps breaking ends.
    """
    how = {pid: _death(process.exitcode) for pid, process in pool.items()}
    dead = {pid for pid, process in pool.items() if process.exitcode not in (0, None, -signal.SIGTERM)}
    held = [index for index in broken if started[index] in dead]
    charged = set(held or broken)
    again: list[int] = []
    for index in broken:
        if index not in charged:
            again.append(index)
            continue
        deaths[index].append(how.get(started[index], "its cause unknown"))
        spec = specs[index]
        if len(deaths[index]) > WORKER_RETRIES:
            on_result(RunResult(spec.algo, spec.seed, error=_died_text(deaths[index])))
            continue
        print(
            f"{spec.algo} seed {spec.seed}: its worker process died ({deaths[index][-1]}); running it again",
            file=sys.stderr,
        )
        again.append(index)
    return again


def _death(exitcode: int | None) -> str:
    """How a process ended, for a message: "killed by SIGKILL", "exit code 3"."""
    if exitcode is None:
        return "its cause unknown"
    if exitcode < 0:
        try:
            return f"killed by {signal.Signals(-exitcode).name}"
        except ValueError:
            return f"killed by signal {-exitcode}"
    return f"exit code {exitcode}"


def _died_text(deaths: list[str]) -> str:
    """The error of a run whose worker died each time it ran: how, the first time and at each retry."""
    retries = len(deaths) - 1
    again = "; ".join(deaths[1:])
    return (
        f"WorkerDied: its worker process died ({deaths[0]}), and again when the run was retried "
        f"{'once' if retries == 1 else f'{retries} times'} ({again})"
    )


_STARTED: Any = None  # in a worker: the parent's array of which worker started each run


def _init_worker(started: Any = None) -> None:
    """Each worker: Ctrl-C is for the parent (which terminates the workers), then one torch thread."""
    global _STARTED
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _STARTED = started
    configure_worker()


def _run_in_worker(index: int, spec: RunSpec) -> RunResult:
    """`run_one` in a pool's worker, noting first (in the parent's shared array) that this process holds the run."""
    if _STARTED is not None:
        _STARTED[index] = os.getpid()
    return run_one(spec)


def _pool_processes(executor: ProcessPoolExecutor) -> dict[int, BaseProcess]:
    """The pool's worker processes by pid (a private attribute, read while the pool runs: `shutdown` clears it)."""
    return dict(getattr(executor, "_processes", None) or {})


def _stop_workers(processes: Sequence[BaseProcess], grace: float = STOP_GRACE_S) -> None:
    """Terminate the workers, wait up to `grace` seconds, then kill those still alive.

    Before `shutdown`: a terminated pool's management thread ends at once, so neither this call nor the join
    `concurrent.futures` does at interpreter exit waits for runs whose results would be thrown away.
    """
    alive = [process for process in processes if process.is_alive()]
    for process in alive:
        process.terminate()
    deadline = time.monotonic() + grace
    for process in alive:
        process.join(max(0.0, deadline - time.monotonic()))
    for process in alive:
        if process.is_alive():
            process.kill()
            process.join(1.0)


def run_ray(specs: Sequence[RunSpec], workers: int | None, address: str | None, on_result: OnResult) -> None:
    """Each run a `ray.remote` task (1 CPU each) on the cluster at `address`, or on a local Ray started here.

    A local instance gets `workers` CPUs (so at most that many runs at once) and is shut down afterwards; a
    cluster is left running. The tasks are spread over the cluster's nodes (Ray's "SPREAD" strategy) rather than
    packed on the node of this process first: each run is a CPU's work for seconds or hours. The workers must be
    able to import sb3_mc and the runs' gym packages (install them on the cluster).
    """
    ray = import_ray()
    started = False
    if not ray.is_initialized():
        # "local": a new instance even if `ray start` runs on this machine (ray.init() alone would join that one)
        init_kwargs: dict[str, Any] = {
            "address": address or "local",
            "include_dashboard": False,
            "log_to_driver": False,
        }
        if not address and workers:
            init_kwargs["num_cpus"] = workers
        try:
            ray.init(**init_kwargs)
        except Exception as error:
            where = f"the Ray cluster at {address}" if address else "a local Ray instance"
            raise CliError(f"cannot start {where}: {type(error).__name__}: {error}") from None
        started = True
    try:
        task = ray.remote(num_cpus=1, max_retries=0, scheduling_strategy="SPREAD")(run_one)
        refs = {task.remote(spec): spec for spec in specs}
        pending = list(refs)
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                try:
                    result = ray.get(ref)
                except Exception as error:  # the task's worker died, or Ray could not run it
                    result = _failed(refs[ref], error)
                on_result(result)
    finally:
        if started:
            ray.shutdown()


def import_ray() -> Any:
    """`import ray`, or a CliError saying how to install it."""
    try:
        import ray
    except ImportError:
        raise CliError(f"--backend ray needs Ray, which is not installed: {RAY_HINT}") from None
    return ray


def run_all(
    specs: Sequence[RunSpec],
    on_result: OnResult,
    backend: str = "local",
    workers: int | None = None,
    ray_address: str | None = None,
) -> None:
    """Run every spec on the chosen backend; `on_result` sees each result as it finishes."""
    if backend == "ray":
        run_ray(specs, workers, ray_address, on_result)
        return
    if backend != "local":
        raise ValueError(f"unknown backend {backend!r}; choose from {', '.join(BACKENDS)}")
    workers = default_workers(len(specs)) if workers is None else workers
    if workers <= 1 or len(specs) <= 1:
        run_serial(specs, on_result)
    else:
        run_local(specs, min(workers, len(specs)), on_result)
