"""Drawing what a belief planner planned: B-PinE's hypotheses and contingency branches."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Circle  # noqa: E402

from ..scenarios import Intersection  # noqa: E402
from ._episode import _save  # noqa: E402
from ._intersection import EGO_COLOUR, OPPONENT_COLOUR, draw_road  # noqa: E402

BRANCH_COLOURS = ("#1f77b4", "#ff7f0e", "#9467bd", "#8c564b")


def plot_contingency_snapshots(
    config: Intersection,
    states: np.ndarray,
    snapshots: Sequence[dict],
    path: str | os.PathLike,
    *,
    truth: np.ndarray | None = None,
    title: str | None = None,
) -> Path:
    """One panel per planning step of a B-PinE episode.

    Args:
        config: the intersection.
        states: `(S + 1, 8)` the episode's joint states.
        snapshots: per panel a dict with `t` (the step), `hypotheses` `(K, 2)` and
            `weights` `(K,)` (the planner's belief), `ego` `(K, T + 1, 4)` and `opponent`
            `(K, T + 1, 4)` (the contingency solution's branches from the state at `t`).
        path: output PNG.
        truth: the opponent's true goal `(2,)`, drawn as a cross.
    """
    states = np.asarray(states)
    n = len(snapshots)
    fig, axes = plt.subplots(1, n, figsize=(3.4 * n, 4.6), squeeze=False)
    r = config.vehicle_radius
    for ax, snap in zip(axes[0], snapshots, strict=True):
        draw_road(ax, config, goal_box_label=None)
        t = int(snap["t"])
        ax.plot(states[: t + 1, 0], states[: t + 1, 1], color=EGO_COLOUR, lw=1, alpha=0.5)
        ax.plot(states[: t + 1, 4], states[: t + 1, 5], color=OPPONENT_COLOUR, lw=1, alpha=0.5)
        ax.add_patch(Circle(states[t, :2], r, color=EGO_COLOUR, alpha=0.8, zorder=4))
        ax.add_patch(Circle(states[t, 4:6], r, color=OPPONENT_COLOUR, alpha=0.8, zorder=4))
        weights = np.asarray(snap["weights"])
        for k, w in enumerate(weights):
            colour = BRANCH_COLOURS[k % len(BRANCH_COLOURS)]
            width = 0.8 + 3.0 * float(w)
            opp = np.asarray(snap["opponent"][k])
            ego = np.asarray(snap["ego"][k])
            ax.plot(opp[:, 0], opp[:, 1], color=colour, lw=width, zorder=3)
            ax.plot(ego[:, 0], ego[:, 1], color=colour, lw=width, ls="--", zorder=3)
            goal = np.asarray(snap["hypotheses"][k])
            ax.scatter(
                goal[0],
                goal[1],
                s=40 + 260 * float(w),
                marker="*",
                color=colour,
                zorder=5,
                edgecolor="black",
                lw=0.5,
            )
        if truth is not None:
            ax.scatter(*np.asarray(truth), marker="x", color="black", s=50, zorder=6)
        shares = ", ".join(f"{w:.2f}" for w in weights)
        ax.set_title(f"step {t}: weights {shares}", fontsize=9)
    # The legend draws what the panels draw: one colour per hypothesis, and the line
    # styles and marks in grey for "any hypothesis".
    n_hyp = max(len(np.asarray(snap["weights"])) for snap in snapshots)
    handles = [
        Line2D([], [], color=colour, lw=2, label=f"hypothesis {k + 1}")
        for k, colour in enumerate(BRANCH_COLOURS[k % len(BRANCH_COLOURS)] for k in range(n_hyp))
    ] + [
        Line2D([], [], color="grey", lw=2, label="opponent's plan"),
        Line2D([], [], color="grey", lw=2, ls="--", label="ego's plan in that branch"),
        Line2D([], [], color="grey", marker="*", mec="black", ls="", label="goal (size = weight)"),
    ]
    if truth is not None:
        handles.append(Line2D([], [], color="black", marker="x", ls="", label="true goal"))
    fig.legend(handles=handles, loc="lower center", ncol=len(handles), fontsize=8)
    fig.suptitle(title or "B-PinE: hypotheses and contingency branches", fontsize=10)
    fig.tight_layout(rect=(0, 0.06, 1, 0.95))
    return _save(fig, path)
