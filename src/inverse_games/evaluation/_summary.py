"""From the per-trial table to the paper's numbers: collision rates with confidence
intervals, and distribution summaries per group and planner."""

from __future__ import annotations

import math

import numpy as np

from ._stats import mean, median, paired_comparison, percentile, wilson_interval
from ._table import Table, as_rows, collision_threshold, group_order, planner_order

Summary = dict[str, dict[str, dict[str, object]]]
"""`{group: {planner: statistics}}` (see `summarise`)."""

_REQUIRED = ("planner", "group", "min_distance")


def _column(rows, name: str) -> np.ndarray:
    """A float column (NaN where the rows lack it)."""
    return np.array([float(r.get(name, math.nan)) for r in rows], dtype=np.float64)


def summarise(
    table: Table,
    *,
    threshold: float | None = None,
    gt: str = "GT",
    confidence: float = 0.95,
    reference: str = "B-PinE",
    threshold_source: str | None = None,
) -> Summary:
    """Statistics per group and planner of a trial table (`trial_table`, `read_trials_csv`).

    Only `planner`, `group` and `min_distance` are required; the statistics of a missing
    column are NaN. Collisions are recomputed from `min_distance` (a stored `collision`
    column is not read, so the rates always match `threshold`).

    Args:
        table: rows (or columns) of the trial table.
        threshold: collision threshold (length units); default `collision_threshold`:
            the smallest `min_distance` over all rows of the planner `gt`.
        gt: the ground-truth planner's name.
        confidence: level of the collision rates' Wilson intervals.
        reference: the planner every other is compared with trial by trial.
        threshold_source: where `threshold` comes from, in words (stored with every
            group's statistics as `threshold_source`); default: the smallest GT minimum
            distance of these rows when `threshold` is `None`, "given" otherwise.

    Returns:
        `{group: {planner: stats}}`, groups sorted (S1, S2, S3), planners in the paper's
        order then the rest; only combinations with trials appear. `stats` holds plain
        Python numbers:

        * `trials` (n), `collisions` (k, trials with `min_distance < threshold`),
          `rate` (k / n), `ci` (`[lo, hi]`, `wilson_interval(k, n, confidence)`),
          `threshold`, `confidence`;
        * `min_distance_median`, `min_distance_p5`, `min_distance_p95` (length units);
        * `relative_cost_median`, `relative_cost_p5`, `relative_cost_p95` (ego cost minus
          the trial's GT ego cost), `cost_ratio_median`;
        * `steering_mean`, `steering_median` (rad^2), `relative_steering_median`,
          `relative_steering_p95`;
        * `ego_failure_rate`, `opponent_failure_rate`: the mean over trials of the
          fraction of steps whose solve failed (the fraction of all steps when every
          episode has the same length).

        * `paired` (every planner but `reference`, in groups where both ran): the
          paired comparison of its collisions with `reference`'s on the same trials
          (`paired_comparison`: `p` the exact McNemar p-value, `difference` this
          planner's rate minus the reference's with Newcombe's interval `ci`,
          `only_first` / `only_second` the trials where only this one / only the
          reference collides), and `reference`.

        Percentiles interpolate linearly (`percentile`) and ignore NaN.
    """
    rows = as_rows(table)
    if not rows:
        raise ValueError("summarise: the trial table is empty")
    missing = [c for c in _REQUIRED if c not in rows[0]]
    if missing:
        raise ValueError(f"summarise: the trial table lacks the columns {missing}")
    if threshold is None:
        threshold = collision_threshold(rows, gt=gt)
        n_gt = sum(str(r["planner"]) == gt for r in rows)
        own = f"the smallest {gt} minimum distance of these {n_gt} trials"
        threshold_source = threshold_source or own
    threshold = float(threshold)
    threshold_source = threshold_source or "given"
    summary: Summary = {}
    for group in group_order([str(r["group"]) for r in rows]):
        in_group = [r for r in rows if str(r["group"]) == group]
        summary[group] = {}
        by_planner = {}
        for planner in planner_order([str(r["planner"]) for r in in_group]):
            sel = [r for r in in_group if str(r["planner"]) == planner]
            by_planner[planner] = sel
            summary[group][planner] = {
                **_stats(sel, threshold, confidence),
                "threshold_source": threshold_source,
            }
        if reference in by_planner:
            ref = {
                int(r["trial"]): float(r["min_distance"]) < threshold for r in by_planner[reference]
            }
            for planner, sel in by_planner.items():
                if planner == reference:
                    continue
                mine = {int(r["trial"]): float(r["min_distance"]) < threshold for r in sel}
                both = sorted(set(mine) & set(ref))
                if both:
                    cmp = paired_comparison(
                        [mine[t] for t in both], [ref[t] for t in both], confidence
                    )
                    summary[group][planner]["paired"] = {**cmp, "reference": reference}
    return summary


def _stats(rows, threshold: float, confidence: float) -> dict[str, object]:
    dist = _column(rows, "min_distance")
    rel = _column(rows, "relative_cost")
    steer = _column(rows, "steering")
    rel_steer = _column(rows, "relative_steering")
    n = len(rows)
    k = int(np.sum(dist < threshold))
    lo, hi = wilson_interval(k, n, confidence)
    return {
        "trials": n,
        "collisions": k,
        "rate": k / n,
        "ci": [lo, hi],
        "threshold": threshold,
        "confidence": confidence,
        "min_distance_median": median(dist),
        "min_distance_p5": percentile(dist, 5),
        "min_distance_p95": percentile(dist, 95),
        "relative_cost_median": median(rel),
        "relative_cost_p5": percentile(rel, 5),
        "relative_cost_p95": percentile(rel, 95),
        "cost_ratio_median": median(_column(rows, "cost_ratio")),
        "steering_mean": mean(steer),
        "steering_median": median(steer),
        "relative_steering_median": median(rel_steer),
        "relative_steering_p95": percentile(rel_steer, 95),
        "ego_failure_rate": mean(_column(rows, "ego_failure_rate")),
        "opponent_failure_rate": mean(_column(rows, "opponent_failure_rate")),
    }


def _num(x: float) -> str:
    return "–" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.4g}"


def _pct(x: float) -> str:
    return f"{100 * x:.2f}%"


def markdown_table(summary: Summary) -> str:
    """The study's tables in Markdown.

    1. Collision rates (the paper's table): one row per group, one column per planner,
       cells `rate% [lo%, hi%] (n)` with the Wilson interval and the number of trials
       (`–` where a planner has no trials in the group).
    2. Distributions: one row per group and planner with the median and 5th percentile
       of the minimum distance, the median and 95th percentile of the relative cost
       (ego cost minus GT ego cost), the median relative steering effort and the ego's
       solve-failure rate (the percentiles the paper's figures mark).
    """
    groups = list(summary)
    planners = planner_order([p for g in groups for p in summary[g]])
    any_stats = next((s for g in groups for s in summary[g].values()), None)
    if any_stats is None:
        raise ValueError("markdown_table: the summary is empty")
    thr, conf = any_stats["threshold"], any_stats["confidence"]
    source = any_stats.get("threshold_source", "the smallest over all GT trials")
    out = [
        f"Collision rate (minimum distance < {thr:.4g}: {source}; "
        f"Wilson {100 * conf:g}% interval; trials)",
        "",
        "| group | " + " | ".join(planners) + " |",
        "|---|" + "---|" * len(planners),
    ]
    for g in groups:
        cells = []
        for p in planners:
            s = summary[g].get(p)
            if s is None:
                cells.append("–")
            else:
                lo, hi = s["ci"]
                cells.append(f"{_pct(s['rate'])} [{_pct(lo)}, {_pct(hi)}] ({s['trials']})")
        out.append(f"| {g} | " + " | ".join(cells) + " |")
    out += [
        "",
        "Distributions per trial (relative = minus the same trial's GT value)",
        "",
        "| group | planner | median min distance | p5 min distance | median relative cost "
        "| p95 relative cost | median relative steering [rad^2] | ego failure rate |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for g in groups:
        for p in planners:
            s = summary[g].get(p)
            if s is None:
                continue
            values = (
                s["min_distance_median"],
                s["min_distance_p5"],
                s["relative_cost_median"],
                s["relative_cost_p95"],
                s["relative_steering_median"],
                s["ego_failure_rate"],
            )
            out.append(f"| {g} | {p} | " + " | ".join(_num(v) for v in values) + " |")
    paired = [
        (g, p, summary[g][p]["paired"])
        for g in groups
        for p in planners
        if p in summary[g] and "paired" in summary[g][p]
    ]
    if paired:
        ref = paired[0][2]["reference"]
        out += [
            "",
            f"Paired with {ref} on the same trials (difference = planner's rate minus "
            f"{ref}'s, Newcombe {100 * conf:g}% interval; exact McNemar p)",
            "",
            f"| group | planner | trials | only planner collides | only {ref} collides "
            "| difference | interval | p |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for g, p, c in paired:
            lo, hi = c["ci"]
            out.append(
                f"| {g} | {p} | {c['n']} | {c['only_first']} | {c['only_second']} | "
                f"{_pct(c['difference'])} | [{_pct(lo)}, {_pct(hi)}] | {c['p']:.3g} |"
            )
    return "\n".join(out) + "\n"
