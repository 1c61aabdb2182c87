"""Run independent work units here, in local worker processes, or on a Ray cluster.

`run_tasks(fn, tasks, on_result=...)` calls `fn(*task)` for every task and hands each
result to `on_result(task, result)` *in this process*, as the results arrive, so the
caller alone writes files (results are recorded as soon as they exist: an interruption
loses only the tasks in flight). The backends give the same results for the same tasks,
because each task's arithmetic does not depend on where it runs:

- `workers=1`, no `ray_address`: in this process.
- `workers > 1`: that many spawned processes on this machine (fork is unsafe once JAX
  has started its threads). One XLA:CPU process keeps only about 1.4 of 2 cores busy,
  so two workers on 2 cores pay.
- `ray_address`: Ray tasks (the `ray` optional extra, `pip install inverse-games[ray]`),
  one CPU each; `"local"` starts a local Ray with `workers` CPUs, anything else is passed
  to `ray.init(address=...)` (for example `"auto"` or `"ray://head:10001"`). The function
  and its arguments travel to the cluster by Ray's serialisation; the workers need this
  package installed.

JAX's precision (`jax_enable_x64`) is the caller's in every backend.
"""

from __future__ import annotations

import os
import signal
from collections.abc import Callable, Sequence
from typing import Any

import jax


def _init_worker(x64: bool) -> None:
    # Ctrl-C is the parent's to handle: it cancels the pool.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    jax.config.update("jax_enable_x64", x64)


def _call(fn: Callable, task: tuple, x64: bool) -> Any:
    jax.config.update("jax_enable_x64", x64)
    return fn(*task)


def run_tasks(
    fn: Callable[..., Any],
    tasks: Sequence[tuple],
    *,
    on_result: Callable[[tuple, Any], None],
    workers: int = 1,
    ray_address: str | None = None,
) -> None:
    """Run `fn(*task)` for every task (see the module docstring); `fn` must be a
    module-level function (it is pickled for the other backends)."""
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    x64 = bool(jax.config.jax_enable_x64)
    if ray_address is not None:
        _run_ray(fn, tasks, on_result, workers, ray_address, x64)
    elif workers == 1 or len(tasks) <= 1:
        for task in tasks:
            on_result(task, fn(*task))
    else:
        _run_processes(fn, tasks, on_result, min(workers, len(tasks)), x64)


def _run_processes(fn, tasks, on_result, workers, x64) -> None:
    import multiprocessing as mp
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    pool = ProcessPoolExecutor(
        max_workers=workers,
        mp_context=mp.get_context("spawn"),
        initializer=_init_worker,
        initargs=(x64,),
    )
    try:
        pending = {pool.submit(fn, *task): task for task in tasks}
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for future in done:
                task = pending.pop(future)
                on_result(task, future.result())
    finally:
        # On an error or Ctrl-C: drop the queued tasks and stop the running ones now
        # (their partial work is never recorded).
        processes = list(getattr(pool, "_processes", {}).values())
        pool.shutdown(wait=False, cancel_futures=True)
        for p in processes:
            if p.is_alive():
                p.terminate()
        for p in processes:
            p.join(timeout=2.0)
            if p.is_alive():
                p.kill()


def ray_available() -> bool:
    try:
        import ray  # noqa: F401
    except ImportError:
        return False
    return True


def _run_ray(fn, tasks, on_result, workers, address, x64) -> None:
    try:
        import ray
    except ImportError:
        raise RuntimeError("--ray-address needs Ray: pip install 'inverse-games[ray]'") from None
    started_here = not ray.is_initialized()
    if started_here:
        if address == "local":
            ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
        else:
            ray.init(address=address, log_to_driver=False)
    remote = ray.remote(num_cpus=1, max_retries=1)(_call)
    try:
        pending = {remote.remote(fn, task, x64): task for task in tasks}
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            for ref in done:
                task = pending.pop(ref)
                on_result(task, ray.get(ref))
    except BaseException:
        for ref in pending:
            ray.cancel(ref, force=True)
        raise
    finally:
        if started_here and os.environ.get("INVERSE_GAMES_KEEP_RAY") != "1":
            ray.shutdown()
