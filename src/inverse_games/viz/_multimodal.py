"""The posterior of a multi-modal belief beside the frame it saw."""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Circle  # noqa: E402

from ..scenarios import Intersection  # noqa: E402
from ._belief import SAMPLE_COLOUR  # noqa: E402
from ._episode import _save  # noqa: E402
from ._intersection import EGO_COLOUR, OPPONENT_COLOUR, draw_road  # noqa: E402


def plot_multimodal_posterior(
    scenario: Intersection,
    frame: np.ndarray,
    state: np.ndarray,
    panels: Mapping[str, np.ndarray],
    truth: np.ndarray,
    path: str | os.PathLike,
    *,
    title: str = "",
) -> Path:
    """The camera frame `(H, W, 3)`, then one panel per entry of `panels` (a title such
    as "frame only" mapped to posterior samples `(n, 2)` of the opponent's goal): the road
    with both cars at `state` `(8,)`, the samples and the true goal `truth` `(2,)`."""
    n = 1 + len(panels)
    fig, axes = plt.subplots(1, n, figsize=(3.0 * n, 3.4), squeeze=False)
    axes = axes[0]
    axes[0].imshow(np.asarray(frame))
    axes[0].set_title("camera frame", fontsize=9)
    axes[0].axis("off")
    r, state = scenario.vehicle_radius, np.asarray(state)
    for ax, (name, samples) in zip(axes[1:], panels.items(), strict=True):
        draw_road(ax, scenario, goal_box_label=None)
        for j, colour in ((0, EGO_COLOUR), (4, OPPONENT_COLOUR)):
            ax.add_patch(Circle(state[j : j + 2], r, color=colour, alpha=0.8))
        s = np.asarray(samples)
        ax.scatter(s[:, 0], s[:, 1], s=2, color=SAMPLE_COLOUR, alpha=0.35)
        ax.plot(*np.asarray(truth), "*", color="k", ms=11, mec="w")
        ax.set_title(name, fontsize=9)
    axes[1].legend(
        handles=[
            Line2D([], [], ls="", marker="o", color=SAMPLE_COLOUR, label="posterior samples"),
            Line2D([], [], ls="", marker="*", color="k", ms=10, label="true goal"),
        ],
        fontsize=7,
        loc="lower left",
    )
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return _save(fig, path, dpi=110)
