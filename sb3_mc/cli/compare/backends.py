"""Running the runs of a comparison: in this process, in a local process pool, or as Ray tasks.

Every backend calls `on_result(result)` in the calling process as soon as a run finishes (in completion
order), so the caller can write its rows at once. A run that raises inside `run_one` comes back as a
`RunResult` with `error` set; a worker that dies (a crashed process, a lost Ray task) is turned into one too.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import time
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from multiprocessing.process import BaseProcess
from typing import Any

from sb3_mc.cli.compare.runs import RunResult, RunSpec, configure_worker, run_one
from sb3_mc.cli.shared import CliError

__all__ = ["BACKENDS", "RAY_HINT", "default_workers", "run_all"]

BACKENDS = ("local", "ray")
RAY_HINT = "pip install 'sb3-mc[ray]'"

OnResult = Callable[[RunResult], None]
STOP_GRACE_S = 2.0  # after Ctrl-C: seconds the terminated workers get before they are killed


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


def run_local(specs: Sequence[RunSpec], workers: int, on_result: OnResult) -> None:
    """A `ProcessPoolExecutor` of `workers` spawned processes (one torch thread each).

    "spawn" starts clean interpreters: no forked copies of torch's thread pools or of the parent's state.
    The workers ignore Ctrl-C (a terminal sends it to the whole process group): this process handles it, by
    terminating them (`_stop_workers`) and re-raising KeyboardInterrupt, so that it exits within seconds.
    """
    context = multiprocessing.get_context("spawn")
    executor = ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=_init_worker)
    processes: dict[int, BaseProcess] = {}
    futures: dict[Future, RunSpec] = {}
    try:
        for spec in specs:
            futures[executor.submit(run_one, spec)] = spec
            processes.update(_pool_processes(executor))  # the pool starts a process per submit, up to `workers`
        pending = set(futures)
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for future in sorted(done, key=lambda f: _order(futures, f)):
                try:
                    result = future.result()
                except Exception as error:  # the worker process died (BrokenProcessPool) or did not pickle
                    result = _failed(futures[future], error)
                on_result(result)
    except BaseException:  # KeyboardInterrupt: stop the runs in progress, drop the queue
        processes.update(_pool_processes(executor))
        _stop_workers(list(processes.values()))
        executor.shutdown(wait=False, cancel_futures=True)
        raise
    executor.shutdown(wait=True)


def _init_worker() -> None:
    """Each worker: Ctrl-C is for the parent (which terminates the workers), then one torch thread."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    configure_worker()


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


def _order(futures: dict[Future, RunSpec], future: Future) -> int:
    return list(futures).index(future)


def run_ray(specs: Sequence[RunSpec], workers: int | None, address: str | None, on_result: OnResult) -> None:
    """Each run a `ray.remote` task (1 CPU each) on the cluster at `address`, or on a local Ray started here.

    A local instance gets `workers` CPUs (so at most that many runs at once) and is shut down afterwards; a
    cluster is left running. The workers must be able to import sb3_mc and the runs' gym packages (install them
    on the cluster).
    """
    ray = import_ray()
    started = False
    if not ray.is_initialized():
        init_kwargs: dict[str, Any] = {"address": address or None, "include_dashboard": False, "log_to_driver": False}
        if not address and workers:
            init_kwargs["num_cpus"] = workers
        try:
            ray.init(**init_kwargs)
        except Exception as error:
            where = f"the Ray cluster at {address}" if address else "a local Ray instance"
            raise CliError(f"cannot start {where}: {type(error).__name__}: {error}") from None
        started = True
    try:
        task = ray.remote(num_cpus=1, max_retries=0)(run_one)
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
