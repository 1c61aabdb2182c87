"""Run independent work units here, in local worker processes, or on a Ray cluster.

`run_tasks(fn, tasks, on_result=...)` calls `fn(*task)` for every task and hands each
result to `on_result(task, result)` *in this process*, as the results arrive, so the
caller alone writes files (results are recorded as soon as they exist: an interruption
loses only the tasks in flight). The backends give the same results for the same tasks,
because each task's arithmetic does not depend on where it runs (on the same kind of
device: Ray gives its tasks no GPU, so compare with a CPU run):

- `workers=1`, no `ray_address`: in this process.
- `workers > 1`: that many spawned processes on this machine (fork is unsafe once JAX
  has started its threads). One XLA:CPU process keeps only about 1.4 of 2 cores busy,
  so two workers on 2 cores pay. When the workers fill the machine (`workers >= CPUs`)
  each is bound to a CPU of its own (`bound_children`): unbound, two processes on 2 cores
  keep about 4 threads runnable (XLA:CPU sizes its thread pool by the CPUs a process
  may use). Measured on 2 cores: one R-MLE study chunk 100 s unbound, 69 s bound; the
  1500-trial study 79.5 -> 75.0 min. Binding changed no bytes of the datasets tested
  (one thread *per operation*, XLA's `--xla_cpu_multi_thread_eigen=false`, was as fast
  but changed the last bits).
- `ray_address`: Ray tasks (the `ray` optional extra, `pip install inverse-games[ray]`),
  one CPU each. A Ray already initialised in this process (`ray.init(...)` by the caller)
  is used as it is; otherwise `"local"` starts a Ray on this machine with `workers` CPUs
  for this call, and anything else is passed to `ray.init(address=...)` (for example
  `"auto"` or `"ray://head:10001"`). `fn` and the tasks' arguments travel by Ray's
  serialisation, each distinct argument object once (a model shared by every task is
  stored once); the workers need this package installed. Numpy arrays among the
  arguments arrive read-only (views of Ray's object store).

A task reports how far it has got with `report_progress(n)`: `run_tasks(...,
on_progress=f)` then calls `f(n)` here as the reports arrive (inline at once, from worker
processes through a queue; Ray tasks do not report, their results only).

JAX's precision (`jax_enable_x64`) is the caller's in every backend: the workers set it
before they unpickle a task (JAX arrays unpickled under the default precision would be
silently cast to float32).

An exception raised by a task surfaces as a `TaskError` naming the task, with the
task's own exception (and the worker's traceback) as its cause; an exception raised by
`on_result`, and Ctrl-C, propagate as they are. In every case the tasks still queued are
dropped and the running ones stopped at once (worker processes terminated, Ray tasks
force-cancelled) before the exception leaves `run_tasks`.
"""

from __future__ import annotations

import contextlib
import logging
import os
import reprlib
import signal
import threading
import time
import warnings
from collections.abc import Callable, Iterator, Sequence
from types import ModuleType
from typing import Any

import jax

_RAY_MISSING = "Ray is not installed here: pip install 'inverse-games[ray]'"
# How long the Ray backend blocks in one `ray.wait`: Python handles Ctrl-C between calls.
_RAY_POLL_S = 0.5
# How often the process backend forwards its workers' progress reports.
_PROGRESS_POLL_S = 0.2
# Where `report_progress` sends a task's reports: the caller's `on_progress` (inline), a
# queue to the caller (a worker process), or nowhere.
_REPORT: Callable[[int], None] | None = None


def report_progress(n: int = 1) -> None:
    """Called by a task of `run_tasks`: `n` more units of its work are done (see the
    module docstring). Does nothing outside a task, or when nobody listens."""
    if _REPORT is not None:
        _REPORT(n)


def fills_machine(workers: int) -> bool:
    """Whether `workers` processes keep every CPU this process may use busy (then each
    worker is bound to one, `bound_children`)."""
    return hasattr(os, "sched_getaffinity") and workers >= len(os.sched_getaffinity(0))


def worker_slot(i: int, workers: int) -> int | None:
    """The CPU slot of the `i`-th of `workers` processes started (for `bound_children`):
    `i` when they fill the machine (`fills_machine`), else `None` (unbound); processes
    started later (a pool's replacements) are unbound."""
    return i if fills_machine(workers) and i < workers else None


@contextlib.contextmanager
def bound_children(slot: int | None) -> Iterator[None]:
    """Processes started inside are bound to the `slot`-th (modulo their number) of the
    CPUs this process may use (`None`: unbound). Why this way: a child inherits the CPU
    mask of the thread that starts it, so every thread it ever has is bound, the ones
    XLA:CPU starts as soon as the package is imported (its thread pool, sized by the
    CPUs it may use) included; binding inside the child would come too late for them.
    The calling thread's own mask is restored on exit. A no-op where the OS has no CPU
    affinity (macOS, Windows)."""
    if slot is None or not hasattr(os, "sched_setaffinity"):
        yield
        return
    before = os.sched_getaffinity(0)
    cpus = sorted(before)
    os.sched_setaffinity(0, {cpus[slot % len(cpus)]})
    try:
        yield
    finally:
        os.sched_setaffinity(0, before)


class TaskError(RuntimeError):
    """A task raised an exception (its `__cause__`); `task` is the task's arguments."""

    def __init__(self, message: str, task: tuple):
        super().__init__(message)
        self.task = task


def require_ray() -> ModuleType:
    """The `ray` module, or a `RuntimeError` saying how to install it."""
    try:
        import ray
    except ImportError:
        raise RuntimeError(_RAY_MISSING) from None
    return ray


def run_tasks(
    fn: Callable[..., Any],
    tasks: Sequence[tuple],
    *,
    on_result: Callable[[tuple, Any], None],
    workers: int = 1,
    ray_address: str | None = None,
    describe: Callable[[tuple], str] | None = None,
    on_progress: Callable[[int], None] | None = None,
) -> None:
    """Run `fn(*task)` for every task (see the module docstring).

    Args:
        fn: a module-level function (it travels to the workers by reference).
        tasks: the argument tuples.
        on_result: called here with `(task, result)` for every task, in the order the
            results arrive.
        workers: worker processes (1: run here), or the CPUs of the Ray started for
            this call with `ray_address="local"`; unused on any other Ray (its CPUs
            decide).
        ray_address: run the tasks on Ray (see the module docstring).
        describe: how an error names a task (default: its position and a short repr of
            its arguments).
        on_progress: called here with `n` for every `report_progress(n)` of a task
            (inline and worker processes; not on Ray).
    """
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    tasks = list(tasks)
    if not tasks:
        return  # nothing to start a pool or a Ray for
    x64 = bool(jax.config.jax_enable_x64)

    def fail(i: int, err: BaseException) -> TaskError:
        task = tasks[i]
        name = describe(task) if describe else f"task {i + 1} of {len(tasks)} {_short(task)}"
        cause = getattr(err, "cause", None)  # Ray's RayTaskError wraps the task's exception
        cause = cause if isinstance(cause, BaseException) else err
        return TaskError(f"{name} failed: {type(cause).__name__}: {cause}", task)

    if ray_address is not None:
        _run_ray(fn, tasks, on_result, workers, ray_address, x64, fail)
    elif workers == 1 or len(tasks) <= 1:
        global _REPORT
        previous, _REPORT = _REPORT, on_progress
        try:
            for i, task in enumerate(tasks):
                try:
                    result = fn(*task)
                except Exception as err:
                    raise fail(i, err) from err
                on_result(task, result)
        finally:
            _REPORT = previous
    else:
        workers = min(workers, len(tasks))
        _run_processes(fn, tasks, on_result, workers, x64, fail, on_progress)


def _short(task: tuple) -> str:
    short = reprlib.Repr()
    short.maxother = short.maxstring = 40
    return short.repr(task)


@contextlib.contextmanager
def sigint_ignored() -> Iterator[None]:
    """Ignore Ctrl-C while starting worker processes: they inherit the ignored SIGINT
    (it is kept across exec, and Python then installs no handler of its own), so a
    Ctrl-C in the terminal, which reaches every process of the group, is acted on by
    this process only. A no-op off the main thread (signals are the main thread's)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def _init_worker(x64: bool, progress=None) -> None:
    # Runs before the worker unpickles any task: the tasks' JAX arrays keep their dtype.
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    jax.config.update("jax_enable_x64", x64)
    global _REPORT
    _REPORT = None if progress is None else progress.put


def _drain(queue, on_progress) -> None:
    while not queue.empty():
        on_progress(queue.get())


def _run_processes(fn, tasks, on_result, workers, x64, fail, on_progress=None) -> None:
    import multiprocessing as mp
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    ctx = mp.get_context("spawn")
    progress = ctx.SimpleQueue() if on_progress is not None else None
    pool = ProcessPoolExecutor(
        max_workers=workers,
        mp_context=ctx,
        initializer=_init_worker,
        initargs=(x64, progress),
    )
    pending = {}
    finished = False
    try:
        # The pool starts its processes as tasks are submitted, in this thread (one per
        # task until `workers` run): the i-th is bound to CPU i when they fill the machine.
        with sigint_ignored():
            for i, task in enumerate(tasks):
                with bound_children(worker_slot(i, workers)):
                    pending[pool.submit(fn, *task)] = i
        while pending:
            timeout = None if progress is None else _PROGRESS_POLL_S
            done, _ = wait(pending, timeout=timeout, return_when=FIRST_COMPLETED)
            if progress is not None:
                _drain(progress, on_progress)
            for future in sorted(done, key=pending.get):
                i = pending.pop(future)
                try:
                    result = future.result()
                except Exception as err:  # the task's, or BrokenProcessPool
                    raise fail(i, err) from err
                on_result(tasks[i], result)
        if progress is not None:
            _drain(progress, on_progress)
        finished = True
    finally:
        if finished:
            pool.shutdown(wait=True)
        else:
            _stop_pool(pool)


def _stop_pool(pool) -> None:
    """Drop the queued tasks and stop the running ones now (their partial work is never
    recorded): terminate the workers, kill those still alive after 2 s."""
    # The pool has no public way to stop running tasks; its processes are in `_processes`.
    processes = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for p in processes:
        if p.is_alive():
            p.terminate()
    for p in processes:
        p.join(timeout=2.0)
        if p.is_alive():
            p.kill()
            p.join()
    # The pool's manager thread joins its processes too; when it reaps one first, our
    # join returns with the exit code not yet recorded, and the process still looks
    # alive for a moment: wait (at most 2 s) until every exit code is known.
    deadline = time.monotonic() + 2.0
    while any(p.exitcode is None for p in processes) and time.monotonic() < deadline:
        time.sleep(0.01)


def _ray_call(x64: bool, refs: list) -> Any:
    """A Ray task: the function and its arguments come as object references (inside a
    list, so that Ray does not resolve them before this runs: JAX's precision first)."""
    import ray

    jax.config.update("jax_enable_x64", x64)
    fn, *args = ray.get(refs)
    return fn(*args)


def _run_ray(fn, tasks, on_result, workers, address, x64, fail) -> None:
    ray = require_ray()
    started_here = not ray.is_initialized()
    if started_here:
        # No dashboard (slow to start, and a port to open); Ray's own messages only when
        # something is wrong: the caller's progress bar is the report.
        kwargs = dict(include_dashboard=False, log_to_driver=False, logging_level=logging.WARNING)
        with warnings.catch_warnings():
            # JAX warns at every fork; Ray's services start by fork-and-exec (subprocess),
            # where the child runs no Python and so cannot deadlock.
            warnings.filterwarnings("ignore", r"os\.fork\(\) was called", RuntimeWarning)
            if address == "local":
                # Ray's own "local": always a new Ray on this machine, never a running one.
                ray.init(address="local", num_cpus=workers, **kwargs)
            else:
                ray.init(address=address, **kwargs)
    remote = ray.remote(num_cpus=1, max_retries=1)(_ray_call)
    stored: dict[int, tuple[Any, Any]] = {}  # id(obj) -> (obj, its ObjectRef)

    def put(obj):
        # Each distinct object is stored once; keeping `obj` keeps its id unique.
        if id(obj) not in stored:
            stored[id(obj)] = (obj, ray.put(obj))
        return stored[id(obj)][1]

    pending = {}
    try:
        for i, task in enumerate(tasks):
            pending[remote.remote(x64, [put(fn), *map(put, task)])] = i
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1, timeout=_RAY_POLL_S)
            for ref in done:
                i = pending.pop(ref)
                try:
                    result = ray.get(ref)
                except Exception as err:  # RayTaskError (the task's), a lost worker, ...
                    raise fail(i, err) from err
                on_result(tasks[i], result)
    except BaseException:
        for ref in pending:
            with contextlib.suppress(Exception):  # a task may have finished meanwhile
                ray.cancel(ref, force=True)
        raise
    finally:
        stored.clear()  # frees the arguments' object-store copies
        if started_here:
            ray.shutdown()
