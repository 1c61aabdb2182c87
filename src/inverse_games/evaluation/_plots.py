"""The study's figures: per group, the distributions of the per-trial metrics by planner.

Like the paper's Monte Carlo figures: minimum inter-agent distance (safety) with the
collision threshold and the 5th percentile marked, cost relative to the ground truth
(efficiency) and steering effort relative to the ground truth (comfort) with the 95th
percentile marked (dashed, as in the paper; the values are the summary's). Box plots:
box = quartiles, line = median, whiskers out to the most extreme trial inside the 5th to
95th percentile range (matplotlib's `whis=(5, 95)`), trials beyond drawn as points.
"""

from __future__ import annotations

import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only; no display needed
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .._io import atomic_path  # noqa: E402
from ._summary import Summary  # noqa: E402
from ._table import Table, as_rows, planner_order  # noqa: E402

_PANELS = (
    # column, y label, percentile marked (dashed), whether GT (identically 0) is shown
    ("min_distance", "minimum inter-agent distance", 5, True),
    ("relative_cost", "ego cost − GT ego cost", 95, False),
    ("relative_steering", "steering effort − GT [rad²]", 95, False),
)


def _values(rows, planner: str, column: str) -> np.ndarray:
    v = np.array([float(r.get(column, np.nan)) for r in rows if r["planner"] == planner])
    return v[~np.isnan(v)]


def _save(fig, path: Path) -> Path:
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format="png", dpi=120)
    finally:
        plt.close(fig)
    return path


FEW = 10  # a group with fewer trials than this shows its trials as points too
# The trials beyond the whiskers: matplotlib's default hollow circles, named so that the
# legend entry draws the same mark.
FLIERS = {"marker": "o", "ms": 3, "markerfacecolor": "none", "markeredgecolor": "k"}


def plot_group(
    table: Table, summary: Summary, group: str, path: str | os.PathLike, *, gt: str = "GT"
) -> Path:
    """One group's figure (three panels, see the module) written to `path` (PNG)."""
    rows = [r for r in as_rows(table) if str(r["group"]) == group]
    if group not in summary or not rows:
        raise ValueError(f"plot_group: no trials in group {group!r}")
    stats = summary[group]
    planners = planner_order([str(r["planner"]) for r in rows])
    threshold = float(next(iter(stats.values()))["threshold"])
    fig, axes = plt.subplots(1, len(_PANELS), figsize=(4.2 * len(_PANELS), 4.0))
    for ax, (column, label, q, with_gt) in zip(axes, _PANELS, strict=True):
        shown = [p for p in planners if with_gt or p != gt]
        data = [_values(rows, p, column) for p in shown]
        keep = [i for i, d in enumerate(data) if d.size]
        if not keep:
            ax.text(0.5, 0.5, "no data", ha="center", va="center", transform=ax.transAxes)
            ax.set_title(label, fontsize=10)
            continue
        shown, data = [shown[i] for i in keep], [data[i] for i in keep]
        pos = np.arange(1, len(shown) + 1)
        boxes = ax.boxplot(data, positions=pos, whis=(5, 95), widths=0.6, flierprops=FLIERS)
        for x, d in zip(pos, data, strict=True):
            if d.size < FEW:  # a box of a few trials hides them: draw every trial too
                jitter = np.linspace(-0.15, 0.15, d.size) if d.size > 1 else np.zeros(1)
                ax.scatter(x + jitter, d, s=12, color="C0", alpha=0.8, zorder=3)
        ax.set_xticks(pos, shown, rotation=30, fontsize=9)
        for x, p in zip(pos, shown, strict=True):
            mark = stats.get(p, {}).get(f"{column}_p{q}", np.nan)
            if np.isfinite(mark):
                ax.hlines(mark, x - 0.4, x + 0.4, colors="C3", linestyles="--", lw=1.2)
        ax.plot([], [], "--", color="C3", lw=1.2, label=f"{q}th percentile")
        if any(len(f.get_xdata()) for f in boxes["fliers"]):  # the hollow circles
            ax.plot([], [], ls="", **FLIERS, label="trials beyond the whiskers")
        if column == "min_distance":
            ax.axhline(
                threshold, color="k", lw=1, ls=":", label=f"collision threshold {threshold:.3g}"
            )
        else:
            ax.axhline(0.0, color="grey", lw=0.8)
        ax.set_title(label, fontsize=10)
        ax.legend(fontsize=8, loc="best")
    n = len({r["trial"] for r in rows})
    points = f"; dots: every trial below {FEW}" if any(d.size < FEW for d in data) else ""
    fig.suptitle(
        f"group {group}: {n} trial{'' if n == 1 else 's'} (box: quartiles; whiskers: within "
        f"the 5th-95th percentile{points})",
        fontsize=11,
    )
    fig.tight_layout()
    return _save(fig, Path(path))


def plot_study(
    table: Table, summary: Summary, out_folder: str | os.PathLike, *, gt: str = "GT"
) -> list[Path]:
    """The study's figures, one per group of `summary` (`plot_group`), written to
    `out_folder/study_<group>.png`; returns their paths in group order."""
    out = Path(out_folder)
    out.mkdir(parents=True, exist_ok=True)
    rows = as_rows(table)
    return [plot_group(rows, summary, g, out / f"study_{g}.png", gt=gt) for g in summary]
