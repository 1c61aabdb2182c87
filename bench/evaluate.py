"""Planning benchmark: real-time planning steps, the 1500-trial study and the S1 study.

Writes bench/results/evaluate.json whole, from three parts (`--parts`, default all; a
call with fewer parts writes a file with fewer sections, it never merges):

- `steps`: bpine_step_ms, one B-PinE planning step for one episode (1000 posterior
  samples, k-means with k = 2, the warm-started two-hypothesis contingency solve),
  median over the steps 16..75 of a recorded left-turn episode replayed step by step,
  after JIT warm-up; its 90th percentile and the mean Newton iterations (target
  <= 20 ms); rmle_step_ms (up to 10 projected-gradient steps through the solver, then the
  plan solve) and bmap_step_ms (sampling, clustering, one solve) the same way.
- `study1500`: the paper's Monte Carlo study, `inverse-games evaluate --trials 1500
  --threshold from-gt --workers 2` (the paper's six planners, B-PinE+paper and
  B-PinE+tracked): study_1500_min (wall minutes, summed over resumed sessions),
  study_planner_cpu_min, collision_threshold, collision_rates `{group: {planner: {"rate",
  "ci", "trials"}}}`, summary (every planner paired against B-PinE), study_sources,
  study_renamed, and study_rerun (the wall time of a folder run later on the same
  trials). A smaller study (`--trials`) gives study_min, study_trials and
  study_1500_min_extrapolated (linear in the trials) instead. Also writes
  docs/study1500_table.md and docs/img/study1500_S1.png.
- `s1`: s1_study, every planner and B-PinE's options on the same S1 trials (`inverse-games
  evaluate --group S1 --group-trials 400`) with the exact-belief planner on the first 100
  of them: `{"trials", "screened", "planners": {name: {"rate", "ci", "trials",
  "collisions"}}, "paired_p": {name: p against B-PinE}, "paired": {...}, ...}`; and
  docs/s1_study_table.md.

The studies' folders live in the work folder (`--work`, default bench/data/, git-ignored):
bench/_studies.py says which folders make each part (the archived layout measured for the
file in git, or a fresh one) and joins them; a missing fresh folder is run first (hours:
bench/README.md), an interrupted one resumed. `--run` (a run folder or `pretrained:NAME`,
default `pretrained:intersection`) is the belief of the steps and of every study this
call runs; it is recorded as `run`.

`--smoke`: the tiny setting of tests/test_bench_smoke.py (B-MAP's steps, 3 of 20
replayed steps measured; a 2-trial GT and B-MAP study of 16 steps in one process; no S1
part unless asked).

Usage: python bench/evaluate.py [--parts steps,study1500,s1] [--run RUN] [--workers 2]
       [--trials 1500] [--s1-trials 400] [--exact-trials 100] [--work DIR] [--out DIR]
       [--docs DIR] [--smoke]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from inverse_games.evaluation import StudyConfig, make_planners, trial_inputs, turns_left  # noqa: E402
from inverse_games.inference import load_run, pretrained  # noqa: E402
from inverse_games.simulation import History, simulate  # noqa: E402

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import _studies  # noqa: E402
from _bench import add_common_arguments, machine, start, write_json  # noqa: E402

PARTS = ("steps", "study1500", "s1")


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


def step_timings(run, smoke: bool = False) -> dict:
    """The `steps` part (module doc); `smoke`: B-MAP only, 20 steps, the last 3 measured."""
    scenario = run.scenario
    planners = make_planners(scenario, run.model, StudyConfig())
    x0, params = trial_inputs(scenario, 0, 0, 64)
    left = np.nonzero(np.asarray(turns_left(scenario, params)))[0]
    i = int(left[0])
    x0, params = x0[i : i + 1], jax.tree_util.tree_map(lambda a: a[i : i + 1], params)
    gt = simulate(scenario, x0, params, steps=20 if smoke else None)  # >= a window
    states, first = gt.states, 17 if smoke else 16
    out = {"episode": i}
    names = (("B-PinE", "bpine"), ("R-MLE", "rmle"), ("B-MAP", "bmap"))
    names = names[2:] if smoke else names
    for name, key in names:
        replay_step_ms(scenario, planners[name], states, params, first=first)  # compile
        med, p90, it = replay_step_ms(scenario, planners[name], states, params, first=first)
        out[f"{key}_step_ms"] = med
        out[f"{key}_step_ms_p90"] = p90
        out[f"{key}_step_iterations"] = it
        print(f"{name}: {med:.1f} ms per step (p90 {p90:.1f}), {it:.1f} Newton iterations")
    return out


def open_run(spec: str):
    """`pretrained:<name>` or a run folder, as `inverse-games evaluate --run` reads it."""
    if spec.startswith("pretrained:"):
        return pretrained(spec[len("pretrained:") :])
    return load_run(Path(spec))


def study1500(args) -> dict:
    """The `study1500` part: its folders (run if missing), joined (bench/_studies.py)."""
    sources = _studies.layout(args.work, _studies.ARCHIVED_1500, _studies.FRESH_1500)
    if sources is _studies.FRESH_1500:
        planners = "GT,B-MAP" if args.smoke else _studies.PLANNERS_1500
        _studies.run_fresh_1500(
            args.work, args.run, args.trials, args.workers, planners, 16 if args.smoke else None
        )
    return {**_studies.plain_section(args.work, sources, args.docs), "study_run": args.run}


def s1(args) -> dict:
    """The `s1` part: the S1 study's folders (run if missing), joined."""
    sources = _studies.layout(args.work, _studies.ARCHIVED_S1, _studies.FRESH_S1)
    if sources is _studies.FRESH_S1:
        _studies.run_fresh_s1(args.work, args.run, args.s1_trials, args.exact_trials, args.workers)
        if args.exact_trials <= 0:
            sources = sources[:1]
    return {"s1_study": {**_studies.s1_section(args.work, sources, args.docs), "run": args.run}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--parts", default=",".join(PARTS), help=f"of {','.join(PARTS)}")
    parser.add_argument("--run", default="pretrained:intersection")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--trials", type=int, default=1500, help="a fresh study1500's trials")
    parser.add_argument("--s1-trials", type=int, default=400)
    parser.add_argument("--exact-trials", type=int, default=100, help="0: no exact belief")
    parser.add_argument("--docs", type=Path, default=None, help="docs/ (smoke: --out/docs)")
    add_common_arguments(parser)
    args = parser.parse_args()
    start(args)
    if args.docs is None:  # a smoke run never writes the shipped tables
        args.docs = args.out / "docs" if args.smoke else HERE.parent / "docs"
    parts = args.parts.split(",")
    if unknown := set(parts) - set(PARTS):
        parser.error(f"--parts: unknown {sorted(unknown)} (known: {', '.join(PARTS)})")
    if args.smoke:
        args.trials, args.s1_trials, args.exact_trials, args.workers = 2, 1, 0, 1
    results = {"machine": machine(), "run": args.run, "parts": parts}
    if "steps" in parts:
        results |= step_timings(open_run(args.run), args.smoke)
    if "study1500" in parts:
        results |= study1500(args)
    if "s1" in parts:
        results |= s1(args)
    write_json(args.out / "evaluate.json", results)


if __name__ == "__main__":
    main()
