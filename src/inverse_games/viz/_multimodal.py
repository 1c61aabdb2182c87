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
from ._layout import fit_titles  # noqa: E402

SAMPLES_LABEL = "samples of the panel's belief"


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
    # The panels may hold the prior as well as posteriors: the legend says "samples" and
    # each panel's title says of which belief.
    axes[1].legend(
        handles=[
            Line2D([], [], ls="", marker="o", color=SAMPLE_COLOUR, label=SAMPLES_LABEL),
            Line2D([], [], ls="", marker="*", color="k", ms=10, label="true goal"),
        ],
        fontsize=7,
        loc="lower left",
    )
    if title:
        fig.suptitle(title, fontsize=10)
    fit_titles(fig)
    return _save(fig, path, dpi=110)


def plot_frames(
    frames: np.ndarray,
    steps: np.ndarray,
    path: str | os.PathLike,
    *,
    dt: float,
    title: str = "",
) -> Path:
    """A strip of camera frames `(n, H, W, 3)` uint8, one panel each, titled by its
    step `steps[i]` and time (`dt` seconds a step)."""
    frames, steps = np.asarray(frames), np.asarray(steps)
    if frames.ndim != 4 or frames.shape[-1] != 3 or len(frames) != len(steps):
        raise ValueError(
            f"plot_frames: frames must be (n, H, W, 3) with one step each, got "
            f"{frames.shape} and {len(steps)} steps"
        )
    n = len(frames)
    fig, axes = plt.subplots(1, n, figsize=(2.2 * n, 2.7), squeeze=False)
    for ax, frame, step in zip(axes[0], frames, steps, strict=True):
        ax.imshow(frame)
        ax.set_title(f"step {int(step)} (t = {int(step) * dt:.1f} s)", fontsize=8)
        ax.axis("off")
    if title:
        fig.suptitle(title, fontsize=9)
    fit_titles(fig)
    return _save(fig, path, dpi=110)


def plot_image_fit(entry: Mapping, path: str | os.PathLike) -> Path:
    """The image path's fit (`train_multimodal`'s `run.json` `"multimodal"` entry): the
    held-out loss at every check (`val_losses`, `(step, loss)` pairs), the step whose
    network is kept (`best_step`, the lowest), and the image decoder's held-out
    negative log-likelihood per feature against a Gaussian that ignores the latent."""
    steps, losses = np.asarray(entry["val_losses"], float).T
    fig, ax = plt.subplots(figsize=(5.0, 3.4))
    ax.plot(steps, losses, marker="o", ms=3, color=SAMPLE_COLOUR, label="held-out loss")
    best = int(entry["best_step"])
    ax.axvline(best, color="black", ls=":", lw=1, label=f"kept: step {best}")
    ax.set_xlabel("Adam step")
    ax.set_ylabel("-log q on held-out episodes")
    decoder = entry.get("image_decoder")
    title = f"image path ({entry['backbone']}, {entry['train_windows']} windows)"
    if decoder:
        title += (
            f"\nimage decoder: {decoder['val_nll_per_feature']:.3f} nats per feature "
            f"(latent-blind {decoder['baseline_nll_per_feature']:.3f})"
        )
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=8)
    fit_titles(fig)
    return _save(fig, path)
