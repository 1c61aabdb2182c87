"""The per-trial table of the study: one row per (trial, planner).

Rows are plain dicts with the columns `TRIAL_COLUMNS` (types in `COLUMN_TYPES`); a
columnar dict of equal-length sequences is accepted wherever a table is read
(`as_rows`). The columns measured relative to the ground truth follow the paper:

* `relative_cost = ego_cost - ego_cost[GT]` of the same trial: the main study's figures
  report "robot costs ... after subtracting the ground-truth game costs" (so GT rows
  have 0, and a planner that does worse than knowing the opponent's goal is positive).
  `cost_ratio = ego_cost / ego_cost[GT]` is kept beside it (1 for GT).
* `relative_steering = steering - steering[GT]`, likewise ("steering effort ... shown
  relative to solving ground truth games").
* `collision = min_distance < threshold` (strict), with `threshold` the smallest
  minimum distance over **all** GT trials (every group): the paper's collision
  threshold ("the minimum inter-agent distance over all ground-truth trials"), so no GT
  trial collides by definition.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from ._metrics import TrialMetrics

PLANNERS: tuple[str, ...] = ("GT", "B-PinE", "B-MAP", "R-MLE", "BP-MLE", "St-BP")
"""The paper's planners, in its order (any other names are accepted too)."""

COLUMN_TYPES: dict[str, type] = {
    "trial": int,
    "planner": str,
    "group": str,
    "min_distance": float,
    "ego_cost": float,
    "relative_cost": float,
    "cost_ratio": float,
    "steering": float,
    "relative_steering": float,
    "ego_failures": int,
    "ego_failure_rate": float,
    "opponent_failures": int,
    "opponent_failure_rate": float,
    "ego_brake_steps": int,
    "collision": bool,
}
"""Type of every column of a trial table."""

TRIAL_COLUMNS: tuple[str, ...] = tuple(COLUMN_TYPES)
"""The columns of a trial table, in the order of the CSV file."""

Table = Sequence[Mapping[str, object]] | Mapping[str, Sequence[object]]
"""A trial table: rows (dicts), or columns (a dict of equal-length sequences)."""


def as_rows(table: Table) -> list[dict[str, object]]:
    """The rows of `table` (a list of row dicts, or a dict of equal-length columns)."""
    if isinstance(table, Mapping):
        lengths = {k: len(v) for k, v in table.items()}
        if len(set(lengths.values())) > 1:
            raise ValueError(f"trial table: columns of different lengths {lengths}")
        n = next(iter(lengths.values()), 0)
        return [{k: table[k][i] for k in table} for i in range(n)]
    return [dict(r) for r in table]


def collision_threshold(table: Table, *, gt: str = "GT") -> float:
    """The paper's collision threshold: the smallest `min_distance` over all rows of the
    ground-truth planner `gt` (length units)."""
    d = [float(r["min_distance"]) for r in as_rows(table) if r["planner"] == gt]
    d = [x for x in d if not math.isnan(x)]
    if not d:
        raise ValueError(
            f"collision_threshold: no {gt!r} rows with a min_distance: the threshold is "
            "defined by the ground-truth trials (pass threshold= explicitly otherwise)"
        )
    return min(d)


def trial_table(
    metrics: Mapping[str, TrialMetrics],
    *,
    gt: str = "GT",
    trials: Sequence[int] | None = None,
) -> list[dict[str, object]]:
    """Rows (`TRIAL_COLUMNS`) of every planner and trial, planner-major.

    Args:
        metrics: `TrialMetrics` per planner name, all over the same `E` trials in the
            same order; must contain the ground-truth planner `gt`.
        gt: name of the ground-truth planner. Its metrics give every row's `group`
            (a trial's group comes from its GT run, whatever the planner), the reference
            of `relative_cost`, `cost_ratio` and `relative_steering`, and the collision
            threshold (`collision_threshold`).
        trials: `E` trial ids (default `0..E-1`).

    Returns:
        A list of row dicts, ready for `write_trials_csv` and `summarise`.
    """
    if gt not in metrics:
        raise ValueError(f"trial_table: no ground-truth planner {gt!r} (have {list(metrics)})")
    ref = metrics[gt]
    n = ref.n_trials
    for name, m in metrics.items():
        if m.n_trials != n:
            raise ValueError(
                f"trial_table: planner {name!r} has {m.n_trials} trials, {gt!r} has {n}"
            )
    ids = list(range(n)) if trials is None else [int(t) for t in trials]
    if len(ids) != n or len(set(ids)) != n:
        raise ValueError(f"trial_table: need {n} distinct trial ids, got {len(ids)}")
    threshold = float(np.nanmin(ref.min_distance))
    rows = []
    for name, m in metrics.items():
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = m.ego_cost / ref.ego_cost
        for i in range(n):
            rows.append(
                {
                    "trial": ids[i],
                    "planner": name,
                    "group": str(ref.group[i]),
                    "min_distance": float(m.min_distance[i]),
                    "ego_cost": float(m.ego_cost[i]),
                    "relative_cost": float(m.ego_cost[i] - ref.ego_cost[i]),
                    "cost_ratio": float(ratio[i]),
                    "steering": float(m.steering[i]),
                    "relative_steering": float(m.steering[i] - ref.steering[i]),
                    "ego_failures": int(m.ego_failures[i]),
                    "ego_failure_rate": float(m.ego_failure_rate[i]),
                    "opponent_failures": int(m.opponent_failures[i]),
                    "opponent_failure_rate": float(m.opponent_failure_rate[i]),
                    "ego_brake_steps": int(m.ego_brake_steps[i]),
                    "collision": bool(m.min_distance[i] < threshold),
                }
            )
    return rows


def planner_order(names: Sequence[str]) -> list[str]:
    """Distinct `names` with the paper's planners first (in `PLANNERS` order), then the
    others in order of first appearance."""
    seen = list(dict.fromkeys(names))
    return [p for p in PLANNERS if p in seen] + [p for p in seen if p not in PLANNERS]


def group_order(names: Sequence[str]) -> list[str]:
    """Distinct group `names` sorted (S1, S2, S3, then any others)."""
    return sorted(dict.fromkeys(names))
