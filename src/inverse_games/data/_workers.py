"""Dataset chunks in worker processes (spawned) or as Ray tasks."""

from __future__ import annotations

import os
import queue
import signal
import time
import traceback
from pathlib import Path

import jax

from .._parallel import bound_children, run_tasks, sigint_ignored, worker_slot
from ._shards import _remove_stale_temporaries, _simulate_shard, _write_chunk, simulate_chunk


def generate_ray(scenario, settings, out, todo, workers, address, bar, record) -> None:
    """Chunks as Ray tasks (`run_tasks`): each returns its chunk's arrays, and this
    process writes the shard and records it in the manifest as it arrives."""
    indices = {start: index for index, start, _ in todo}

    def write(task, arrays) -> None:
        _, _, start, stop = task
        record(_write_chunk(out, indices[start], start, stop, arrays))
        if bar:
            bar.update(settings["steps"])

    run_tasks(
        simulate_chunk,
        [(scenario, settings, start, stop) for _, start, stop in todo],
        on_result=write,
        workers=workers,
        ray_address=address,
        describe=lambda task: f"simulating episodes [{task[2]}, {task[3]})",
    )


def _terminated(*_):
    raise SystemExit(143)  # unwinds: an unfinished shard's temporary file is removed


def _worker_main(scenario, settings, out, x64, tasks, results, parent_pid) -> None:
    """A worker process: simulate the chunks taken from `tasks` and report on `results`
    (`("step", None)`, `("done", entry)` or `("error", index, text)`).
    Ctrl-C is the parent's to handle: the parent terminates the workers."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _terminated)
    # A spawned process starts with JAX's defaults; use the parent's precision.
    jax.config.update("jax_enable_x64", x64)
    out = Path(out)

    def step(*_):
        if os.getppid() != parent_pid:  # the parent died: stop rather than run on
            raise SystemExit(1)
        results.put(("step", None))

    while (task := tasks.get()) is not None:
        index, start, stop = task
        try:
            entry = _simulate_shard(scenario, settings, out, index, start, stop, step)
        except Exception:
            results.put(("error", index, traceback.format_exc()))
            return
        results.put(("done", entry))


def generate_parallel(scenario, settings, out, todo, workers, bar, record) -> None:
    """Chunks in `workers` spawned processes; each shard is recorded in the manifest here
    (by this process only) as soon as its worker reports it written. On any exception,
    Ctrl-C included, the workers are terminated at once (killed if they do not exit within
    a second); shards reported by then are recorded, half-written temporaries removed."""
    import multiprocessing as mp

    ctx = mp.get_context("spawn")  # fork is unsafe once JAX has started its threads
    tasks, results = ctx.Queue(), ctx.Queue()
    for task in todo:
        tasks.put(task)
    for _ in range(workers):
        tasks.put(None)
    spans = {index: (start, stop) for index, start, stop in todo}
    args = (scenario, settings, str(out), bool(jax.config.jax_enable_x64), tasks, results)
    procs = [
        ctx.Process(target=_worker_main, args=(*args, os.getpid()), daemon=True)
        for _ in range(workers)
    ]

    def handle(message) -> bool:
        kind = message[0]
        if kind == "step":
            if bar:
                bar.update(1)
        elif kind == "done":
            record(message[1])
            return True
        else:
            _, index, text = message
            start, stop = spans[index]
            raise RuntimeError(
                f"simulating episodes [{start}, {stop}) failed in a worker process:\n{text}"
            )
        return False

    finished = 0
    try:
        # Workers inherit an ignored SIGINT (kept across exec): a Ctrl-C in the terminal
        # reaches every process of the group, and only this one should act on it. Workers
        # that fill the machine get a CPU each (`bound_children`).
        with sigint_ignored():
            for i, p in enumerate(procs):
                with bound_children(worker_slot(i, workers)):
                    p.start()
        while finished < len(todo):
            try:
                message = results.get(timeout=0.2)
            except queue.Empty:
                dead = [p for p in procs if p.exitcode not in (None, 0)]
                if dead:
                    raise RuntimeError(
                        f"a worker process (pid {dead[0].pid}) died with exit code "
                        f"{dead[0].exitcode}; finished shards are kept, run again to resume"
                    ) from None
                if all(p.exitcode == 0 for p in procs):
                    try:  # a last report may have been sent just before the exit
                        message = results.get(timeout=1.0)
                    except queue.Empty:
                        raise RuntimeError("worker processes exited with chunks left") from None
                else:
                    continue
            finished += handle(message)
        for p in procs:
            p.join(timeout=10)
    finally:
        started = [p for p in procs if p.pid is not None]
        for p in started:
            if p.is_alive():
                p.terminate()
        deadline = time.monotonic() + 1.0
        for p in started:
            p.join(timeout=max(0.0, deadline - time.monotonic()))
            if p.is_alive():
                p.kill()
                p.join()
        if finished < len(todo):
            # Shards written before the interruption whose report is already here.
            while True:
                try:
                    message = results.get_nowait()
                except (queue.Empty, OSError, EOFError, ValueError):
                    break
                if message[0] == "done" and (out / message[1]["file"]).is_file():
                    record(message[1])
            _remove_stale_temporaries(out)
        for q in (tasks, results):
            q.cancel_join_thread()
            q.close()
