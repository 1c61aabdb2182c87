"""Drawing what a belief planner planned: B-PinE's hypotheses and contingency branches."""

from __future__ import annotations

import itertools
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
from ._layout import bottom_legend, fit_titles  # noqa: E402

BRANCH_COLOURS = ("#1f77b4", "#ff7f0e", "#9467bd", "#8c564b")
MAX_EXACT_MATCH = 7  # hypotheses matched over all permutations up to this many


def _assignment(previous: np.ndarray, current: np.ndarray) -> list[int]:
    """For each row of `current` `(K, d)` the row of `previous` `(J, d)` it continues
    (the matching with the least total distance), or -1 where `K > J` leaves it new.
    Exact over permutations for a few hypotheses, greedy by distance beyond."""
    cost = np.linalg.norm(current[:, None, :] - previous[None, :, :], axis=-1)
    k, j = cost.shape
    if max(k, j) <= MAX_EXACT_MATCH:
        if k <= j:
            options = (
                [*zip(range(k), c, strict=True)] for c in itertools.permutations(range(j), k)
            )
        else:
            options = (
                [*zip(r, range(j), strict=True)] for r in itertools.permutations(range(k), j)
            )
        pairs = min(options, key=lambda ps: sum(cost[r, c] for r, c in ps))
    else:
        pairs, rows, cols = [], set(), set()
        for flat in np.argsort(cost, axis=None):
            r, c = divmod(int(flat), j)
            if r not in rows and c not in cols:
                pairs.append((r, c))
                rows.add(r)
                cols.add(c)
    out = [-1] * k
    for r, c in pairs:
        out[r] = c
    return out


def hypothesis_identities(snapshots: Sequence[dict]) -> list[list[int]]:
    """A stable identity per hypothesis of every snapshot (`hypotheses` `(K, 2)`): the
    first snapshot's in its order, then each hypothesis takes the identity whose latest
    goal it is matched to (least total distance over the identities seen so far), and
    an unmatched one a new identity. Why: the planner's clusters come in no fixed order,
    so colouring by position in the array swapped the colours between panels when two
    clusters swapped places."""
    latest: dict[int, np.ndarray] = {}  # identity -> its goal in the last panel it was in
    identities = []
    for snap in snapshots:
        goals = np.asarray(snap["hypotheses"], float).reshape(len(snap["weights"]), -1)
        known = list(latest)
        if known:
            matches = _assignment(np.stack([latest[i] for i in known]), goals)
        else:
            matches = [-1] * len(goals)
        ids = []
        for match, goal in zip(matches, goals, strict=True):
            ids.append(known[match] if match >= 0 else len(latest))
            latest[ids[-1]] = goal
        identities.append(ids)
    return identities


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
            A hypothesis keeps its colour and number across panels
            (`hypothesis_identities`), whatever its place in the arrays.
        path: output PNG.
        truth: the opponent's true goal `(2,)`, drawn as a cross.
    """
    states = np.asarray(states)
    n = len(snapshots)
    fig, axes = plt.subplots(1, n, figsize=(3.4 * n, 4.6), squeeze=False)
    r = config.vehicle_radius
    identities = hypothesis_identities(snapshots)
    for ax, snap, ids in zip(axes[0], snapshots, identities, strict=True):
        draw_road(ax, config, goal_box_label=None)
        t = int(snap["t"])
        ax.plot(states[: t + 1, 0], states[: t + 1, 1], color=EGO_COLOUR, lw=1, alpha=0.5)
        ax.plot(states[: t + 1, 4], states[: t + 1, 5], color=OPPONENT_COLOUR, lw=1, alpha=0.5)
        ax.add_patch(Circle(states[t, :2], r, color=EGO_COLOUR, alpha=0.8, zorder=4))
        ax.add_patch(Circle(states[t, 4:6], r, color=OPPONENT_COLOUR, alpha=0.8, zorder=4))
        weights = np.asarray(snap["weights"])
        for k, w in enumerate(weights):
            colour = BRANCH_COLOURS[ids[k] % len(BRANCH_COLOURS)]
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
        pairs = sorted(zip(ids, weights.tolist(), strict=True))  # by identity, not array slot
        shares = ", ".join(f"#{i + 1} {w:.2f}" for i, w in pairs)
        ax.set_title(f"step {t}: weights {shares}", fontsize=9)
    # The legend draws what the panels draw: one colour per hypothesis, and the line
    # styles and marks in grey for "any hypothesis".
    n_hyp = 1 + max(max(ids, default=-1) for ids in identities)
    handles = [
        Line2D(
            [],
            [],
            color=BRANCH_COLOURS[k % len(BRANCH_COLOURS)],
            lw=2,
            label=f"hypothesis #{k + 1}",
        )
        for k in range(n_hyp)
    ] + [
        Line2D([], [], color="grey", lw=2, label="opponent's plan"),
        Line2D([], [], color="grey", lw=2, ls="--", label="ego's plan in that branch"),
        Line2D([], [], color="grey", marker="*", mec="black", ls="", label="goal (size = weight)"),
    ]
    if truth is not None:
        handles.append(Line2D([], [], color="black", marker="x", ls="", label="true goal"))
    bottom = bottom_legend(fig, handles, fontsize=8)
    fig.suptitle(title or "B-PinE: hypotheses and contingency branches", fontsize=10)
    fit_titles(fig, rect=(0, bottom, 1, 0.95))
    return _save(fig, path)
