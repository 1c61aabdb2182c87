"""The Monte Carlo planning study: every planner on the same randomised trials.

A study folder holds

    study.json      settings (study configuration, scenario, the belief run's identity),
                    and every finished chunk with its file, checksum and timing
    chunks/         chunk-CCCCC.csv: the rows of every planner for one chunk of trials
    trials.csv      all rows (written when every chunk is done)
    summary.json    `summarise` of the rows (collision rates with Wilson intervals, ...)
    table.md        the Markdown tables; figures/ the paper's figures

Trial `i` draws its initial state and true goals with `fold_in(PRNGKey(seed), i)` (the
scenario's `sample_episode`): the opponent plays the game with its true goal and the
ego's true goal against the ego's actual motion (the simulator's opponent), and every
planner meets the same trials. Chunks are simulated in lockstep; a short last chunk is
padded with the following trial indices (simulated, then dropped), so every chunk has
the same shapes (one compilation per process) and the same arithmetic wherever it runs:
the same seed gives the same table with one process, several, or Ray. An interrupted
study resumes: finished chunk files are verified by checksum and kept.
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
import warnings
from pathlib import Path

import jax

from .._compile_cache import enable_compile_cache
from .._io import atomic_path, sha256_file, write_json
from .._parallel import run_tasks
from .._progress import progress_bar
from ..data import same_scenario, scenario_config
from ..inference import TrainedRun
from ._chunk import run_chunk, trial_inputs, trial_keys  # noqa: F401
from ._config import StudyConfig
from ._csv import read_trials_csv, write_trials_csv
from ._planners import make_planners
from ._plots import plot_study
from ._result import MIN_OWN_GT_TRIALS, StudyResult
from ._summary import markdown_table, summarise
from ._table import collision_threshold

STUDY_FILE = "study.json"
# Settings added later, with the values studies made before them had.
LEGACY = {
    "risk_aversion": 0.0,
    "merge_distance": 0.0,
    "equilibria": "tracked",
    "threshold": "from-gt",
}
VERSION = 1


class StudyError(ValueError):
    """A study folder that cannot be used (another configuration, a corrupt file)."""


def _chunk_task(scenario, model, config_dict, index, cache=None):
    """A chunk as a picklable work unit (for worker processes and Ray). `cache`:
    `(folder, pid of the study's process)` or `None`; the cache is used in worker
    processes only (the study's own process has compiled, and keeps, its own setting)."""
    if cache is not None and os.getpid() != cache[1]:
        # A fresh worker has compiled nothing yet, so the setting takes effect; a folder
        # that cannot be made leaves the cache off (it only saves time).
        enable_compile_cache(cache[0])
    return run_chunk(scenario, model, StudyConfig(**_from_dict(config_dict)), index)


def _from_dict(d: dict) -> dict:
    return {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}


def _settings(run: TrainedRun, config: StudyConfig) -> dict:
    return {
        "version": VERSION,
        "scenario": scenario_config(run.scenario),
        "run": {"folder": str(run.folder), "model_sha256": run.info["model"]["sha256"]},
        "config": config.to_dict(),
        "x64": bool(jax.config.jax_enable_x64),
    }


def _read_study(out: Path) -> dict | None:
    path = out / STUDY_FILE
    if not path.exists():
        return None
    try:
        info = json.loads(path.read_text())
        ok = isinstance(info["settings"], dict) and isinstance(info["chunks"], dict)
        for entry in info["chunks"].values():
            ok = ok and isinstance(entry, dict) and {"file", "sha256"} <= set(entry)
    except (json.JSONDecodeError, KeyError, TypeError, AttributeError):
        ok = False
    if not ok:
        raise StudyError(f"{path}: not a study file (corrupt or foreign)")
    return info


def _check_same(path: Path, old: dict, new: dict) -> None:
    """Refuse to resume a study with other settings, naming what differs."""
    diffs = []
    for key in ("version", "scenario", "x64"):
        same = (
            same_scenario(old.get(key), new.get(key))
            if key == "scenario"
            else old.get(key) == new.get(key)
        )
        if not same:
            diffs.append(f"{key}: {old.get(key)!r} -> {new.get(key)!r}")
    if old.get("run", {}).get("model_sha256") != new["run"]["model_sha256"]:
        before = old.get("run", {}).get("folder")
        diffs.append(f"belief model: run {before} -> {new['run']['folder']}")
    # A setting added since the old study was made had the value that reproduces what
    # the study did then (B-PinE without cluster merging or risk aversion).
    legacy = {**StudyConfig().to_dict(), **LEGACY}
    oc = {**legacy, **old.get("config", {})}
    nc = {**legacy, **new["config"]}
    for c in (oc, nc):  # the same planners in another order are the same study
        if isinstance(c.get("planners"), list):
            c["planners"] = sorted(c["planners"], key=lambda p: json.dumps(p, sort_keys=True))
        if c.get("collision_threshold"):  # a threshold given: how else to get one is moot
            c["threshold"] = None
    for key in sorted(set(oc) | set(nc)):
        if oc.get(key) != nc.get(key):
            diffs.append(f"{key}: {oc.get(key)!r} -> {nc.get(key)!r}")
    if diffs:
        raise StudyError(
            f"{path}: the study there was made with other settings ({'; '.join(diffs)}); "
            "use another --out folder, or the same settings to resume"
        )


def run_study(
    run: TrainedRun,
    out: str | Path,
    config: StudyConfig | None = None,
    *,
    workers: int = 1,
    ray_address: str | None = None,
    progress: bool = True,
    compilation_cache: bool = True,
    threshold_source: str | None = None,
) -> StudyResult:
    """Run (or resume) the study of `run`'s belief model in folder `out`.

    Args:
        run: a trained belief run (`load_run`) of any scenario (its hooks measure and
            group the trials: `AbstractScenario.agent_positions`, `trial_groups`).
        out: the study folder (created; an existing one is resumed if its settings
            match, refused naming the difference otherwise).
        config: `StudyConfig` (default: the paper's 1500 trials).
        workers: chunks simulated at once, in worker processes (or Ray CPUs with
            `ray_address="local"`).
        ray_address: run the chunks as Ray tasks (see `inverse_games._parallel`).
        progress: a progress bar over the simulation steps.
        compilation_cache: worker processes keep their XLA compilations in this
            process's `jax_compilation_cache_dir` if it has one (the `inverse-games`
            command's, `enable_compile_cache`), else in `out/jax-cache`, so that a
            worker loads what another one compiled, and a resumed study compiles nothing
            again (a worker pays about 4 minutes of compilation on its first chunk on 2
            cores). The cached programs are the same programs: results do not change.
        threshold_source: where a given `config.collision_threshold` comes from, in
            words (kept in `study.json` and `summary.json`).

    Returns:
        The summary (`summarise` of all rows), also written to `summary.json`.
    """
    config = StudyConfig() if config is None else config
    require_float64()
    scenario = run.scenario
    # Settings the planners refuse: before any file.
    n_planners = len(make_planners(scenario, run.model, config))
    config, threshold_source = _resolve_threshold(scenario, config, threshold_source)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    info = _read_study(out)
    stored = None if info is None else info.get("settings", {}).get("config", {}).get("chunk")
    config = dataclasses.replace(config, chunk=chunk_size(config, workers, stored))
    settings = _settings(run, config)
    if info is None:
        info = {"settings": settings, "chunks": {}}
    else:
        _check_same(out / STUDY_FILE, info["settings"], settings)
    if threshold_source is not None:
        info["threshold_source"] = threshold_source
    n_chunks = -(-config.trials // config.chunk)
    done = {}
    for key, entry in info["chunks"].items():
        path = out / entry["file"]
        if path.is_file() and sha256_file(path) == entry["sha256"]:
            done[int(key)] = entry
    info["chunks"] = {str(k): v for k, v in sorted(done.items())}
    _write_json(out / STUDY_FILE, info)
    todo = [i for i in range(n_chunks) if i not in done]
    # The bar counts simulation steps (each chunk's planners in turn, all its trials in
    # lockstep): it moves within a chunk, in this process and in worker processes.
    per_chunk = n_planners * (config.steps or scenario.episode_steps)
    bar = progress_bar(
        n_chunks * per_chunk,
        f"study: {config.trials} trials x {n_planners} planners",
        enabled=progress and bool(todo),
        initial=len(done) * per_chunk,
    )

    def record(task, result):
        index = task[3]
        path = out / "chunks" / f"chunk-{index:05d}.csv"
        write_trials_csv(path, result["rows"])
        info["chunks"][str(index)] = {
            "file": str(path.relative_to(out)),
            "sha256": sha256_file(path),
            "seconds": result["seconds"],
        }
        _write_json(out / STUDY_FILE, info)
        if bar is not None and ray_address is not None:  # Ray tasks report no steps
            bar.update(per_chunk)

    # The process's own persistent cache when it has one (every `inverse-games` command
    # does: a new study then loads what earlier ones compiled), else one in the folder.
    folder = jax.config.jax_compilation_cache_dir or str(out / "jax-cache")
    cache = (folder, os.getpid()) if compilation_cache else None
    tasks = [(scenario, run.model, config.to_dict(), i, cache) for i in todo]
    tic = time.perf_counter()
    try:
        run_tasks(
            _chunk_task,
            tasks,
            on_result=record,
            workers=workers,
            ray_address=ray_address,
            on_progress=None if bar is None else bar.update,
        )
    finally:
        if bar is not None:
            bar.close()
        # Wall time of the work, summed over resumed sessions (for the benchmarks).
        info["wall_s"] = info.get("wall_s", 0.0) + time.perf_counter() - tic
        info["workers"] = workers if ray_address is None else f"ray:{ray_address}:{workers}"
        _write_json(out / STUDY_FILE, info)
    return finish_study(out)


def chunk_size(config: StudyConfig, workers: int, stored: int | None = None) -> int:
    """Trials per chunk: at most `config.chunk`, and few enough that each of `workers`
    gets a chunk (12 trials on 2 workers: 2 chunks of 6). A study being resumed keeps
    the chunking it started with (`stored`) when that is within `config.chunk`. A trial's
    draws do not depend on its chunk; its arithmetic may differ in the last bits between
    lockstep batches of different sizes, so `study.json` records the chunk."""
    if isinstance(stored, int) and not isinstance(stored, bool) and 1 <= stored <= config.chunk:
        return stored
    return max(1, min(config.chunk, -(-config.trials // max(1, workers))))


def finish_study(out: str | Path) -> StudyResult:
    """Merge a complete study's chunks: `trials.csv` (collisions with the study's
    threshold), `summary.json`, `table.md` and the figures. A threshold taken from fewer
    than `MIN_OWN_GT_TRIALS` of the study's own GT trials is named so in the table, with
    a warning: its rates are not comparable with a study on the stored threshold."""
    out = Path(out)
    info = _read_study(out)
    if info is None:
        raise StudyError(f"{out}: no {STUDY_FILE} (not a study folder)")
    config = StudyConfig(**_from_dict(info["settings"]["config"]))
    n_chunks = -(-config.trials // config.chunk)
    missing = [i for i in range(n_chunks) if str(i) not in info["chunks"]]
    if missing:
        raise StudyError(f"{out}: chunks {missing} are not done yet; run the study to finish")
    rows = []
    for i in range(n_chunks):
        entry = info["chunks"][str(i)]
        path = out / entry["file"]
        if not path.is_file() or sha256_file(path) != entry["sha256"]:
            raise StudyError(f"{path}: missing or changed since it was written; run the study")
        rows.extend(read_trials_csv(path))
    source = info.get("threshold_source")
    if config.collision_threshold:
        threshold = config.collision_threshold
    else:
        threshold = collision_threshold(rows)
        n_gt = sum(r["planner"] == "GT" for r in rows)
        source = f"the smallest GT minimum distance of this study's {n_gt} trials"
        if n_gt < MIN_OWN_GT_TRIALS:
            source += (
                f" (fewer than {MIN_OWN_GT_TRIALS}: a noisy threshold, not comparable with "
                "studies on the scenario's stored one)"
            )
            warnings.warn(f"{out}: collision threshold {threshold:.4g} from {source}", stacklevel=2)
    for row in rows:
        row["collision"] = bool(row["min_distance"] < threshold)
    write_trials_csv(out / "trials.csv", rows)
    summary = summarise(rows, threshold=threshold, threshold_source=source)
    _write_json(out / "summary.json", summary)
    with atomic_path(out / "table.md") as tmp:
        tmp.write_text(markdown_table(summary))
    plot_study(rows, summary, out / "figures")
    return StudyResult(out, summary, float(threshold), source or "given")


def require_float64() -> None:
    """Studies run in double precision, as `inverse-games evaluate` does: in single
    precision the trials' random draws (`scenario.sample_episodes`) and the simulations
    differ, so a study would silently play other trials than its screening or another
    study of the same seed."""
    if not jax.config.jax_enable_x64:
        raise StudyError(
            "studies run in float64 (the CLI's precision; in float32 the same seed draws "
            "other trials): call jax.config.update('jax_enable_x64', True) first"
        )


def _resolve_threshold(scenario, config: StudyConfig, source: str | None):
    """The config with `threshold = "reference"` replaced by the scenario's stored
    threshold (`collision_threshold` set), and its source in words."""
    if config.collision_threshold:
        return config, source or "given"
    reference = scenario.reference_threshold if config.threshold == "reference" else None
    if reference is None:
        return config, None  # the study's own GT runs decide, when they are all done
    value, words = reference
    return dataclasses.replace(config, collision_threshold=float(value)), words


def _write_json(path: Path, data) -> None:
    write_json(path, data, sort_keys=False)
