"""A study of one group of trials (for example S1) with the statistical power a rare group
needs.

S1 (the opponent turns left and passes the crossing first) is about 5% of the paper's
randomised trials: the 1500-trial study has about 80 of them, too few to tell planners
apart. `run_group_study` draws trials from the same randomisation (trial `i` from
`fold_in(seed, i)`, as in `run_study`), runs GT on them chunk by chunk (the
*screening*), keeps the ones GT's run puts in the group until there are `target` of them,
and then runs every planner on exactly those trials (`run_study` with `trial_ids`), so
that all comparisons are paired: `summary.json` and `table.md` hold each planner's exact
McNemar test and the interval of its rate difference against B-PinE.

The collision threshold is the paper's, the smallest GT minimum distance over *all*
screened trials (not just the group's). The planners' run simulates the chosen trials in
other batches than the screening did; a trial's group is then its new GT run's, which
can differ in a few borderline trials (counted in `group.json`).

    OUT/screen.json      screened chunks (file, checksum), what was found
    OUT/screen/          chunk-CCCCC.csv: GT rows of every screened trial
    OUT/group.json       the group, the chosen trials, the threshold
    OUT/study/           the study of the chosen trials (`run_study`'s folder)
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

from .._io import sha256_file
from .._parallel import run_tasks
from ._config import StudyConfig
from ._csv import read_trials_csv, write_trials_csv
from ._result import ScreeningResult, StudyResult
from ._study import StudyError, _from_dict, _write_json, require_float64, run_chunk, run_study

SCREEN_FILE = "screen.json"
ROUND = 8  # screening chunks per worker and round


def _screen_task(scenario, config_dict, index):
    return run_chunk(scenario, None, StudyConfig(**_from_dict(config_dict)), index)


def screen_trials(
    scenario,
    out: str | Path,
    *,
    group: str = "S1",
    target: int = 400,
    seed: int = 0,
    chunk: int = 50,
    steps: int = 0,
    max_trials: int = 100_000,
    workers: int = 1,
    ray_address: str | None = None,
    progress: bool = True,
) -> ScreeningResult:
    """Run GT on trials `0, 1, 2, ...` in chunks of `chunk` (`workers` chunks at a time)
    until `target` of them fall in `group`; resumable (finished chunks are kept in
    `out/screen/`, checked by checksum; a screening done for a larger target serves a
    smaller one). Returns a `ScreeningResult` (the first `target` trials of the group, the
    trials run, the smallest GT minimum distance of all of them); `StudyError` if
    `max_trials` do not hold enough."""
    require_float64()
    out = Path(out)
    (out / "screen").mkdir(parents=True, exist_ok=True)
    config = StudyConfig(trials=max_trials, seed=seed, chunk=chunk, planners=("GT",), steps=steps)
    settings = {"seed": seed, "chunk": chunk, "steps": steps, "scenario": _scenario_id(scenario)}
    path = out / SCREEN_FILE
    info = json.loads(path.read_text()) if path.is_file() else {"settings": settings, "chunks": {}}
    stored = info.get("settings")
    if not (
        isinstance(stored, dict)
        and {k: v for k, v in stored.items() if k != "scenario"}
        == {k: v for k, v in settings.items() if k != "scenario"}
        and same_scenario(stored.get("scenario"), settings["scenario"])
    ):
        raise StudyError(
            f"{path}: screened with other settings ({info.get('settings')}); use another --out"
        )
    rows_of: dict[int, list[dict]] = {}
    for key, entry in info["chunks"].items():
        file = out / entry["file"]
        if file.is_file() and sha256_file(file) == entry["sha256"]:
            rows_of[int(key)] = read_trials_csv(file)
    info["chunks"] = {k: v for k, v in info["chunks"].items() if int(k) in rows_of}

    def found() -> list[int]:
        return [
            int(r["trial"])
            for c in sorted(rows_of)
            for r in rows_of[c]
            if r["planner"] == "GT" and str(r["group"]) == group
        ]

    def record(task, result):
        index = task[2]
        file = out / "screen" / f"chunk-{index:05d}.csv"
        write_trials_csv(file, result["rows"])
        rows_of[index] = result["rows"]
        info["chunks"][str(index)] = {
            "file": str(file.relative_to(out)),
            "sha256": sha256_file(file),
        }
        _write_json(path, info)
        if bar is not None:
            bar.update(1)
            bar.set_postfix({group: len(found())})

    from tqdm.auto import tqdm

    bar = tqdm(desc=f"screening for {group}", unit="chunk", disable=not progress)
    bar.update(len(rows_of))
    try:
        while len(found()) < target:
            # The next chunks in order, as many as the group's rate so far says are
            # needed (at least one), up to `ROUND` per worker: every round starts new
            # worker processes, which compile again, so a round of only `workers`
            # chunks would spend about half its time compiling.
            done = sorted(rows_of)
            n_found, n_done = len(found()), len(done) * chunk
            rate = max(n_found / n_done, 1e-3) if n_done else None
            need = workers if rate is None else math.ceil((target - n_found) / rate / chunk)
            first = next(i for i in range(len(done) + 1) if i not in rows_of)
            todo = [i for i in range(first, first + max(1, min(ROUND * workers, need)))]
            todo = [i for i in todo if i not in rows_of and i * chunk < max_trials]
            if not todo:
                raise StudyError(
                    f"{max_trials} trials screened, {n_found} in {group} (wanted {target})"
                )
            tasks = [(scenario, config.to_dict(), i) for i in todo]
            run_tasks(
                _screen_task, tasks, on_result=record, workers=workers, ray_address=ray_address
            )
    finally:
        bar.close()
    gt = [r for c in sorted(rows_of) for r in rows_of[c] if r["planner"] == "GT"]
    result = ScreeningResult(
        group, tuple(found()[:target]), len(gt), min(float(r["min_distance"]) for r in gt)
    )
    info["found"] = {"group": group, "screened": result.screened, "threshold": result.threshold}
    _write_json(path, info)
    return result


def same_scenario(a, b) -> bool:
    from ..data import same_scenario as same

    return same(a, b)


def _scenario_id(scenario) -> dict:
    from ..data import scenario_config

    return scenario_config(scenario)


def run_group_study(
    run,
    out: str | Path,
    config: StudyConfig | None = None,
    *,
    group: str = "S1",
    target: int = 400,
    workers: int = 1,
    ray_address: str | None = None,
    progress: bool = True,
) -> StudyResult:
    """The study of `run`'s belief on `target` trials of `group` (module docstring):
    screening, then every planner of `config` on the chosen trials. `config.trials` and
    `trial_ids` are set here. Returns `run_study`'s result (with the paired comparisons
    against B-PinE), restricted to nothing: trials whose new GT run is in another group
    keep their group."""
    config = StudyConfig() if config is None else config
    out = Path(out)
    screened = screen_trials(
        run.scenario,
        out,
        group=group,
        target=target,
        seed=config.seed,
        chunk=config.chunk,
        steps=config.steps,
        workers=workers,
        ray_address=ray_address,
        progress=progress,
    )
    ids = screened.trial_ids
    chosen = dataclasses.replace(
        config, trials=len(ids), trial_ids=ids, collision_threshold=screened.threshold
    )
    source = f"the smallest GT minimum distance of all {screened.screened} screened trials"
    result = run_study(
        run,
        out / "study",
        chosen,
        workers=workers,
        ray_address=ray_address,
        progress=progress,
        threshold_source=source,
    )
    rows = read_trials_csv(out / "study" / "trials.csv")
    moved = sorted(
        int(r["trial"]) for r in rows if r["planner"] == "GT" and str(r["group"]) != group
    )
    _write_json(
        out / "group.json",
        {**dataclasses.asdict(screened), "trial_ids": list(ids), "regrouped": moved,
         "config": chosen.to_dict()},
    )  # fmt: skip
    return result
