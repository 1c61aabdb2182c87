"""Dataset chunks here, in worker processes or as Ray tasks: one path, `run_tasks`.

Each task simulates one chunk of episodes and returns its arrays; this process alone
writes the shard and records it in the manifest as it arrives (`record`), so an
interruption loses only the chunks in flight, and their half-written temporaries are
removed. The workers report every simulated step (`report_progress`), which moves the
bar here; Ray tasks do not report, so their bar moves a chunk at a time.
"""

from __future__ import annotations

from .._parallel import report_progress, run_tasks
from . import _shards
from ._shards import _remove_stale_temporaries, _write_chunk


def _step(*_) -> None:
    report_progress(1)


def _chunk(scenario, settings, start, stop) -> dict:
    """A task: chunk `[start, stop)` simulated (one progress report a step). Called
    through its module, so that a test's replacement of it is seen here."""
    return _shards.simulate_chunk(scenario, settings, start, stop, progress=_step)


def generate_chunks(scenario, settings, out, todo, *, workers, address, bar, record) -> None:
    """Simulate the chunks `todo` (`(index, start, stop)` each) with `workers` processes
    (1: in this process) or on the Ray at `address`, writing each one's shard and
    `record`ing its manifest entry as it arrives."""
    indices = {start: index for index, start, _ in todo}

    def write(task, arrays) -> None:
        _, _, start, stop = task
        record(_write_chunk(out, indices[start], start, stop, arrays))
        if bar and address is not None:
            bar.update(settings["steps"])

    try:
        run_tasks(
            _chunk,
            [(scenario, settings, start, stop) for _, start, stop in todo],
            on_result=write,
            workers=workers,
            ray_address=address,
            describe=lambda task: f"simulating episodes [{task[2]}, {task[3]})",
            on_progress=bar.update if bar else None,
        )
    finally:
        _remove_stale_temporaries(out)
