"""How the study's conclusions depend on the grouping rule, and a B-PinE variant on S1.

Reads a finished study folder (default bench/data/study1500), re-simulates its GT runs
(deterministic: the recomputed GT minimum distances are checked against trials.csv) and
writes bench/results/study_groups.json with

- group_sizes: `{rule: {S1, S2, S3}}` for the crossing rule (the study's) and the box
  rule (`intersection_groups(rule="box")`);
- collision_rates_box: the study's collision table regrouped by the box rule (same
  threshold, same trials, Wilson 95% intervals);
- crossing_margin_s: for left turns, how long before the opponent the ego passes the
  paths' crossing point in GT (seconds; negative: the opponent first), as percentiles;
- variants: `{name: {"trials", "collisions", "rate", "ci", "ego_failure_rate"}}` for
  B-PinE variants (branching time "divergence"; hedge_memory 0.9; both) replayed on the
  S1 trials (crossing rule) in one batch, next to the study's own B-PinE settings on the
  same trials (one batch: its arithmetic, hence a chaotic S1 outcome, can differ from
  the study's chunks).

Minimum distances and groups are `evaluation.trial_metrics`'.

`--smoke` (tests/test_bench_smoke.py) reads the smoke study of bench/evaluate.py
(`--study`), without the variants.

Usage: python bench/study_groups.py [--study DIR] [--no-variants] [--out DIR] [--smoke]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from inverse_games.data import episode_keys  # noqa: E402
from inverse_games.evaluation import (  # noqa: E402
    StudyConfig,
    adapter_for,
    intersection_groups,
    path_crossing_times,
    read_trials_csv,
    study_config_from_dict,
    summarise,
    trial_inputs,
    trial_metrics,
    turns_left,
    wilson_interval,
)
from inverse_games.inference import load_run  # noqa: E402
from inverse_games.planning import BeliefSettings, BPinE  # noqa: E402
from inverse_games.simulation import simulate  # noqa: E402

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from _bench import WORK, add_common_arguments, write_json  # noqa: E402
from _bench import start as start_bench  # noqa: E402


def _cat(parts):
    return jax.tree_util.tree_map(lambda *a: jnp.concatenate(a), *parts)


def gt_runs(scenario, config: StudyConfig) -> dict:
    """Every trial's GT run re-simulated chunk by chunk as the study ran them, measured:
    `min_distance`, `group` (the study's crossing rule) and `box` groups `(N,)`, and
    `margin` `(N,)`: how long before the opponent the ego passes the paths' crossing
    point (steps; `inf` where a path does not cross)."""
    steps = config.steps or scenario.episode_steps
    adapter = adapter_for(scenario)
    parts = []
    for start in range(0, config.trials, config.chunk):
        x0, p = trial_inputs(scenario, config.seed, start, start + config.chunk)
        keys = episode_keys(config.seed + 1, start, start + config.chunk)
        batch = simulate(scenario, x0, p, steps=steps, key=keys[0], planner_keys=keys)
        n = min(config.chunk, config.trials - start)
        batch = jax.tree_util.tree_map(lambda a, n=n: a[:n], batch)
        m = trial_metrics(scenario, batch)
        ego_xy, opp_xy = (np.asarray(a) for a in adapter.positions(np.asarray(batch.states)))
        ego_t, opp_t = path_crossing_times(ego_xy, opp_xy)
        parts.append(
            {
                "min_distance": m.min_distance,
                "group": np.asarray(m.group),
                "box": intersection_groups(scenario, batch, rule="box"),
                "margin": opp_t - ego_t,
                "left": np.asarray(turns_left(scenario, batch.params)),
            }
        )
    return {k: np.concatenate([part[k] for part in parts]) for k in parts[0]}


def variant_rates(scenario, model, config, trials, threshold, variants) -> dict:
    """B-PinE with other options on the given trials (one batch): collisions below the
    study's threshold with Wilson intervals, failures, median minimum distance."""
    x0s, ps, ks = [], [], []
    for t in trials:
        x0, p = trial_inputs(scenario, config.seed, t, t + 1)
        x0s.append(x0)
        ps.append(p)
        ks.append(episode_keys(config.seed + 1, t, t + 1))
    x0, params, keys = jnp.concatenate(x0s), _cat(ps), jnp.concatenate(ks)
    settings = BeliefSettings(samples=config.samples, hypotheses=config.hypotheses)
    out = {}
    for name, options in variants.items():
        tic = time.perf_counter()
        planner = BPinE(scenario, model, settings, **options)
        batch = simulate(
            scenario,
            x0,
            params,
            steps=config.steps or scenario.episode_steps,
            planner=planner,
            key=keys[0],
            planner_keys=keys,
        )
        m = trial_metrics(scenario, batch, groups=np.full(len(trials), "S1"))
        d = m.min_distance
        k, n = int(np.sum(d < threshold)), len(trials)
        out[name] = {
            "options": {key: str(v) for key, v in options.items()},
            "trials": n,
            "collisions": k,
            "rate": k / n,
            "ci": list(wilson_interval(k, n)),
            "ego_failure_rate": float(np.asarray(batch.ego_failures).mean()),
            "min_distance_median": float(np.median(d)),
            "seconds": time.perf_counter() - tic,
        }
        print(f"{name}: {k}/{n} collisions, {out[name]['seconds']:.0f} s", flush=True)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--study", type=Path, default=WORK / "study1500")
    parser.add_argument("--no-variants", action="store_true")
    add_common_arguments(parser)
    args = parser.parse_args()
    start_bench(args)
    args.no_variants |= args.smoke
    info = json.loads((args.study / "study.json").read_text())
    config = study_config_from_dict(info["settings"]["config"])
    run = load_run(info["settings"]["run"]["folder"])
    scenario = run.scenario
    rows = read_trials_csv(args.study / "trials.csv")
    gt = gt_runs(scenario, config)
    gt_rows = sorted((r for r in rows if r["planner"] == "GT"), key=lambda r: r["trial"])
    # The re-simulation matches the study's GT runs to rounding, not bit for bit, in a few
    # trials (another process and compilation); count them, and keep the study's own
    # (crossing-rule) groups.
    stored = np.asarray([r["min_distance"] for r in gt_rows])
    mismatch = int(np.sum(np.abs(gt["min_distance"] - stored) > 1e-6))
    assert mismatch <= 0.02 * len(stored), f"{mismatch} GT runs differ from the study's"
    study_groups = np.asarray([r["group"] for r in gt_rows])
    regrouped = int(np.sum(gt["group"] != study_groups))
    groups = {"crossing": study_groups, "box": gt["box"]}
    sizes = {
        rule: {g: int(np.sum(v == g)) for g in ("S1", "S2", "S3")} for rule, v in groups.items()
    }
    box_rows = [dict(r, group=str(groups["box"][r["trial"]])) for r in rows]
    threshold = float(stored.min())
    box = summarise(box_rows, threshold=threshold)
    margin = gt["margin"][gt["left"]] * scenario.dt
    margin = margin[np.isfinite(margin)]
    out = {
        "study": str(args.study),
        "gt_resimulated_differing_1e-6": mismatch,
        "gt_resimulated_crossing_group_changes": regrouped,
        "threshold": threshold,
        "group_sizes": sizes,
        "collision_rates_box": {
            g: {
                p: {"rate": s["rate"], "ci": s["ci"], "trials": s["trials"]} for p, s in per.items()
            }
            for g, per in box.items()
        },
        "crossing_margin_s": {  # none where no GT left turn crosses (a tiny study)
            f"p{q}": float(np.percentile(margin, q)) if margin.size else None
            for q in (5, 10, 18, 25, 50, 75, 95)
        },
    }
    print(json.dumps(out["group_sizes"]), json.dumps(out["crossing_margin_s"]))
    if not args.no_variants:
        s1 = [int(t) for t in np.nonzero(groups["crossing"] == "S1")[0]]
        variants = {
            "B-PinE (study settings)": {},
            "B-PinE divergence branching": {"branching_time": "divergence"},
            "B-PinE hedge memory 0.9": {"hedge_memory": 0.9},
            "B-PinE hedge memory 0.9, divergence": {
                "hedge_memory": 0.9,
                "branching_time": "divergence",
            },
        }
        out["variants_S1"] = variant_rates(scenario, run.model, config, s1, threshold, variants)
    write_json(args.out / "study_groups.json", out, indent=2)


if __name__ == "__main__":
    main()
