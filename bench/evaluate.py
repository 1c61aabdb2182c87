"""Planning benchmark: real-time planning steps and the paper's 1500-trial study.

Writes bench/results/evaluate.json with
- bpine_step_ms: one B-PinE planning step for one episode (1000 posterior samples,
  k-means with k = 2, the warm-started two-hypothesis contingency solve), median over
  the steps 16..75 of a recorded left-turn episode replayed step by step, after JIT
  warm-up; also its 90th percentile and the mean Newton iterations. Target <= 20 ms.
- rmle_step_ms: the same for one R-MLE step (up to 10 projected-gradient steps through
  the solver, then the plan solve).
- bmap_step_ms: the same for B-MAP (sampling, clustering, ordinary solve), for scale.
- study_1500_min: wall minutes of `inverse-games evaluate --trials 1500` (the paper's six
  planners and B-PinE+paper, the paper's B-PinE beside the library's default, `--workers
  2`), read from the study folder (`study.json` sums the wall time
  over resumed sessions); the study is run first if the folder has none. For a smaller
  study folder (`--study`), `study_min` with `study_trials` and
  `study_1500_min_extrapolated` (linear in the trials) instead.
- collision_rates: `{group: {planner: {"rate", "ci", "trials"}}}` from its summary, plus
  the per-planner wall seconds of the chunks and the group sizes. A planner run later on
  the same 1500 trials (the default B-PinE after a change) is joined into them by
  bench/study_combined.py, which checks that GT's rows agree.
- s1_study (with `--s1`): `inverse-games evaluate --group S1 --group-trials 400`
  (bench/configs/s1_study.toml: every planner and B-PinE's options on the same S1
  trials): `{"trials", "screened", "planners": {name: {"rate", "ci", "trials"}},
  "paired_p": {name: p against B-PinE}, "paired": {name: the whole comparison}}`; and
  `s1_exact`, the same for the exact-belief planner on the first `--exact-trials` S1
  trials of the same screening (bench/configs/s1_exact.toml). Planners run later on the
  same screening and chunks pair with these trial by trial: bench/s1_combined.py joins
  their folders into `s1_study` and docs/s1_study_table.md.

`--run` (a run folder or `pretrained:<name>`, default `pretrained:intersection`) is the
belief of the step timings and of every study run by this call; it is recorded as `run`
(and the 1500-trial study's as `study_run`). Figures of an earlier call that this one
does not measure (`--skip-study`, `--exact-trials 0`) are kept.

bench/results/s1_study_state.tar.gz holds the S1 study's folder (screening, chunks,
summary; no compilation cache) as measured: `tar xzf bench/results/s1_study_state.tar.gz
-C bench/data` and `--s1 bench/data/s1-episodes` read it instead of running it again, and
the exact study reuses its screening.

Usage: python bench/evaluate.py [--study DIR] [--workers 2] [--skip-study]
       [--s1 DIR] [--exact-trials 100] [--run RUN]
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from inverse_games._io import atomic_path  # noqa: E402
from inverse_games.evaluation import StudyConfig, make_planners, trial_inputs  # noqa: E402
from inverse_games.evaluation._groups import turns_left  # noqa: E402
from inverse_games.inference import pretrained  # noqa: E402
from inverse_games.simulation import History, simulate  # noqa: E402

HERE = Path(__file__).resolve().parent


def replay_step_ms(scenario, planner, states, params, *, first=16):
    """Median, p90 wall ms and mean iterations of `planner.plan` for one episode,
    replayed along recorded `states` (1, S + 1, nx) from step `first` on."""
    keys = jax.random.split(jax.random.PRNGKey(0), states.shape[0])
    carry = planner.init(scenario, states[:, 0], params, key=keys)
    times, iters = [], []
    for t in range(states.shape[1] - 1):
        hist = History(states=states, t=jnp.asarray(t, jnp.int32))
        tic = time.perf_counter()
        plan, carry = planner.plan(carry, hist, key=jax.random.PRNGKey(t))
        jax.block_until_ready(plan.controls)
        if t >= first:  # steps before include the compilations and the prior-only steps
            times.append(1e3 * (time.perf_counter() - tic))
            iters.append(float(np.asarray(plan.iterations).mean()))
    return float(np.median(times)), float(np.percentile(times, 90)), float(np.mean(iters))


def step_timings(run) -> dict:
    scenario = run.scenario
    planners = make_planners(scenario, run.model, StudyConfig())
    x0, params = trial_inputs(scenario, 0, 0, 64)
    left = np.nonzero(np.asarray(turns_left(scenario, params)))[0]
    i = int(left[0])
    x0, params = x0[i : i + 1], jax.tree_util.tree_map(lambda a: a[i : i + 1], params)
    gt = simulate(scenario, x0, params)
    states = gt.states
    out = {"episode": i}
    for name, key in (("B-PinE", "bpine"), ("R-MLE", "rmle"), ("B-MAP", "bmap")):
        replay_step_ms(scenario, planners[name], states, params)  # compile
        med, p90, it = replay_step_ms(scenario, planners[name], states, params)
        out[f"{key}_step_ms"] = med
        out[f"{key}_step_ms_p90"] = p90
        out[f"{key}_step_iterations"] = it
        print(f"{name}: {med:.1f} ms per step (p90 {p90:.1f}), {it:.1f} Newton iterations")
    return out


def study(folder: Path, run: str, workers: int, skip: bool) -> dict:
    info_path = folder / "study.json"
    if not (folder / "summary.json").is_file():
        if skip:
            return {}
        cmd = [
            sys.executable,
            "-c",  # the installed command's entry point (`-m` of a submodule warns)
            "import sys; from inverse_games.cli import main; sys.exit(main())",
            "evaluate",
            "--run",
            run,
            "--trials",
            "1500",
            "--planners",  # the paper's six, and the paper's B-PinE beside the default
            "GT,B-PinE,B-MAP,R-MLE,BP-MLE,St-BP,B-PinE+paper",
            "--threshold",  # the paper's rule on its 1500 trials exactly
            "from-gt",
            "--workers",
            str(workers),
            "--out",
            str(folder),
            "--quiet",
        ]
        subprocess.run(cmd, check=True)
    info = json.loads(info_path.read_text())
    summary = json.loads((folder / "summary.json").read_text())
    rates = {
        group: {
            p: {"rate": s["rate"], "ci": s["ci"], "trials": s["trials"]} for p, s in per.items()
        }
        for group, per in summary.items()
    }
    seconds = {}
    for entry in info["chunks"].values():
        for p, s in entry["seconds"].items():
            seconds[p] = seconds.get(p, 0.0) + s
    trials = int(info["settings"]["config"]["trials"])
    minutes = info["wall_s"] / 60
    figures = {"study_trials": trials, "study_min": minutes}
    if trials == 1500:
        figures["study_1500_min"] = minutes
    else:  # a smaller study: say so, and scale its wall time (linear in trials)
        figures["study_1500_min_extrapolated"] = minutes * 1500 / trials
    return {
        **figures,
        "study_workers": info.get("workers"),
        "study_planner_cpu_min": {p: s / 60 for p, s in seconds.items()},
        "collision_threshold": next(iter(next(iter(summary.values())).values()))["threshold"],
        "collision_rates": rates,
        "summary": summary,
    }


def _load(spec: str):
    """`pretrained:<name>` or a run folder, as `inverse-games evaluate --run` reads it."""
    if spec.startswith("pretrained:"):
        return pretrained(spec[len("pretrained:") :])
    from inverse_games.inference import load_run

    return load_run(Path(spec))


def _evaluate(args: list[str]) -> None:
    cmd = [
        sys.executable,
        "-c",  # the installed command's entry point (`-m` of a submodule warns)
        "import sys; from inverse_games.cli import main; sys.exit(main())",
        "evaluate",
        *args,
    ]
    subprocess.run(cmd, check=True)


def group_study(folder: Path, run: str, config: Path, target: int, workers: int) -> dict:
    """An S1 study (run first if its folder has no summary) and its S1 figures."""
    if not (folder / "study" / "summary.json").is_file():
        _evaluate(
            ["--run", run, "--group", "S1", "--group-trials", str(target), "--config", str(config)]
            + ["--workers", str(workers), "--out", str(folder), "--quiet"]
        )
    group = json.loads((folder / "group.json").read_text())
    summary = json.loads((folder / "study" / "summary.json").read_text())
    s1 = summary["S1"]
    return {
        "trials": s1["GT"]["trials"],
        "screened": group["screened"],
        "chosen": len(group["trial_ids"]),
        "regrouped": len(group["regrouped"]),
        "threshold": group["threshold"],
        "planners": {
            p: {
                "rate": s["rate"],
                "ci": s["ci"],
                "trials": s["trials"],
                "collisions": s["collisions"],
            }
            for p, s in s1.items()
        },
        "paired_p": {p: s["paired"]["p"] for p, s in s1.items() if "paired" in s},
        "paired": {p: s["paired"] for p, s in s1.items() if "paired" in s},
        "other_group_trials": {g: per["GT"]["trials"] for g, per in summary.items() if g != "S1"},
    }


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--study", type=Path, default=HERE / "data" / "study1500")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--skip-study", action="store_true")
    parser.add_argument("--s1", type=Path, default=None, help="S1 study folder (run if new)")
    parser.add_argument("--exact-trials", type=int, default=100, help="0: no exact study")
    parser.add_argument("--s1-trials", type=int, default=400)
    parser.add_argument("--run", default="pretrained:intersection")
    args = parser.parse_args()
    sys.path.insert(0, str(HERE))
    from solver import machine

    studied = study(args.study, args.run, args.workers, args.skip_study)
    results = {
        "machine": machine(),
        "run": args.run,
        **step_timings(_load(args.run)),
        **studied,
        **({"study_run": args.run} if studied else {}),
    }
    if args.s1 is not None:
        configs = HERE / "configs"
        results["s1_study"] = group_study(
            args.s1, args.run, configs / "s1_study.toml", args.s1_trials, args.workers
        )
        exact = args.s1.with_name(args.s1.name + "-exact")
    if args.s1 is not None and args.exact_trials > 0:
        if not (exact / "screen.json").is_file():  # the same screening serves it
            exact.mkdir(parents=True, exist_ok=True)
            shutil.copy(args.s1 / "screen.json", exact / "screen.json")
            shutil.copytree(args.s1 / "screen", exact / "screen")
        results["s1_exact"] = group_study(
            exact,
            args.run,
            configs / "s1_exact.toml",
            args.exact_trials,
            args.workers,
        )
    out = HERE / "results" / "evaluate.json"
    if out.is_file():  # figures this call did not measure stay as they were
        old = json.loads(out.read_text())
        old.setdefault("study_run", old.get("run", "pretrained:intersection"))
        results = {**old, **results}
    with atomic_path(out) as tmp:
        tmp.write_text(json.dumps(results, indent=1) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
