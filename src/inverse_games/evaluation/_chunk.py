"""One chunk of a study's trials: its random draws and every planner's simulation."""

from __future__ import annotations

import time
from collections.abc import Callable

import jax
import jax.numpy as jnp

from .._parallel import report_progress
from ..data import episode_keys
from ..scenarios import AbstractScenario
from ..simulation import PIDTracking, simulate
from ._config import StudyConfig
from ._metrics import trial_metrics
from ._planners import make_planners
from ._table import trial_table


def trial_inputs(scenario: AbstractScenario, seed: int, start: int, stop: int | None = None):
    """Initial states `(n, nx)` and true parameters of trials `[start, stop)`, or of the
    trials whose indices are the sequence `start` (when `stop` is None)."""
    return scenario.sample_episodes(trial_keys(seed, start, stop))


def trial_keys(seed: int, start, stop: int | None = None) -> jax.Array:
    """`fold_in(PRNGKey(seed), i)` for the trials `i` in `[start, stop)` (or in the
    sequence `start`): trial `i` always gets the same key, whatever its batch."""
    if stop is not None:
        return episode_keys(seed, start, stop)
    base = jax.random.PRNGKey(seed)
    return jax.vmap(lambda e: jax.random.fold_in(base, e))(jnp.asarray(list(start)))


def run_chunk(
    scenario: AbstractScenario,
    model,
    config: StudyConfig,
    index: int,
    progress: Callable[[str], None] | None = None,
) -> dict:
    """Simulate chunk `index` with every planner: `{"rows": [...], "seconds": {planner:
    wall seconds}}` (rows of `trial_table`; their `collision` is recomputed with the
    whole study's threshold when the chunks are merged)."""
    start = index * config.chunk
    stop = min(start + config.chunk, config.trials)
    # The ids of the chunk's trials, padded with the ids that follow the last one.
    ids = list(config.ids[start:stop])
    ids += [config.ids[-1] + 1 + i for i in range(config.chunk - len(ids))]
    x0, params = trial_inputs(scenario, config.seed, ids)
    keys = trial_keys(config.seed + 1, ids)
    steps = config.steps or scenario.episode_steps
    metrics, seconds, groups = {}, {}, None
    planners = make_planners(scenario, model, config)
    for name in _planner_order(tuple(planners), index):
        planner = planners[name]
        tic = time.perf_counter()
        batch = simulate(
            scenario,
            x0,
            params,
            steps=steps,
            planner=planner,
            key=keys[0],
            planner_keys=keys,
            progress=_step_done,  # the study's bar (run_tasks' on_progress), if any
            tracking=PIDTracking() if config.tracking else None,
        )
        batch = jax.tree_util.tree_map(lambda a, n=stop - start: a[:n], batch)
        metrics[name] = trial_metrics(scenario, batch, groups=groups)
        if name == "GT":
            groups = metrics[name].group
        seconds[name] = time.perf_counter() - tic
        if progress is not None:
            progress(name)
    metrics = {name: metrics[name] for name in planners}  # the rows in the usual order
    rows = trial_table(metrics, trials=ids[: stop - start])
    return {"rows": rows, "seconds": {name: seconds[name] for name in planners}}


def _step_done(step: int, steps: int) -> None:
    report_progress(1)


def _planner_order(names: tuple[str, ...], index: int) -> tuple[str, ...]:
    """The order chunk `index` runs its planners in: GT first (its groups are every
    planner's), then the others, reversed in odd chunks. Why: two workers starting at
    once then compile different planners first, and with the compilation cache
    (`run_study`) each loads what the other has compiled instead of compiling it too.
    The results do not depend on the order."""
    first, rest = names[:1], names[1:]
    return first + (rest[::-1] if index % 2 else rest)
