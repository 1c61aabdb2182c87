"""Pictures of learned beliefs: learning curves, posterior snapshots, learned priors and
likelihood landscapes. Inputs are plain arrays (no model objects)."""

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
from matplotlib.ticker import MaxNLocator  # noqa: E402

from ..scenarios import AbstractScenario, GoalMixture, Intersection  # noqa: E402
from ._episode import _save  # noqa: E402
from ._intersection import EGO_COLOUR, OPPONENT_COLOUR, draw_road, legend  # noqa: E402

SAMPLE_COLOUR = "#1f77b4"


def plot_learning_curve(history: Sequence[dict], path: str | os.PathLike) -> Path:
    """Negative ELBO (train and validation), its two terms, and the failed-solve fraction
    per epoch, from a run's history (`run.json`'s `history`)."""
    epochs = [h["epoch"] for h in history]
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.4))
    ax = axes[0]
    ax.plot(epochs, [h["train_loss"] for h in history], "o-", ms=3, label="train")
    ax.plot(epochs, [h["val_loss"] for h in history], "s-", ms=3, label="validation")
    ax.set_ylabel("negative ELBO per window (+ const)")
    ax.set_title("loss", fontsize=10)
    ax = axes[1]
    for key, style in (("reconstruction", "-"), ("kl", "--")):
        # Every line has markers: after one epoch a line is a single point, and a line
        # without markers would draw nothing beside its legend entry.
        ax.plot(
            epochs,
            [h[f"train_{key}"] for h in history],
            style,
            marker="o",
            ms=3,
            label=f"train {key}",
        )
        ax.plot(
            epochs,
            [h[f"val_{key}"] for h in history],
            style,
            marker="s",
            ms=3,
            label=f"validation {key}",
        )
    ax.set_title("reconstruction and KL terms", fontsize=10)
    ax = axes[2]
    ax.plot(epochs, [100 * h["train_failed_fraction"] for h in history], "o-", ms=3, label="train")
    ax.plot(
        epochs, [100 * h["val_failed_fraction"] for h in history], "s-", ms=3, label="validation"
    )
    ax.set_ylabel("solves not converged [%]")
    ax.set_title("failed solves (masked)", fontsize=10)
    for ax in axes:
        ax.set_xlabel("epoch")
        _epoch_ticks(ax, epochs)
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
    if len(epochs) == 1:  # one point per line: say so rather than look like a broken plot
        fig.suptitle("one epoch: a point per quantity, no curve yet", fontsize=9)
    fig.tight_layout()
    return _save(fig, path, dpi=110)


def _epoch_ticks(ax, epochs: Sequence[int]) -> None:
    """Whole epochs on the x axis. Why not `MaxNLocator(integer=True)` alone: over a
    range shorter than one epoch (a single epoch) it falls back to fractional ticks,
    which crowd into each other; a few epochs get a tick each, in a range padded by half
    an epoch."""
    lo, hi = min(epochs), max(epochs)
    ax.set_xlim(lo - 0.5, hi + 0.5)
    if len(set(epochs)) <= 8:
        ax.set_xticks(sorted(set(epochs)))
    else:
        ax.xaxis.set_major_locator(MaxNLocator(nbins=8, integer=True))


def _window_title(end: int, window: int) -> str:
    """A snapshot's title by the window's start, as `--steps` names it, and the steps
    it observes."""
    return f"window start {end - window}: steps {end - window + 1}-{end}"


def _mixture_density_1d(mixture: GoalMixture, x: np.ndarray) -> np.ndarray:
    out = np.zeros_like(x)
    for w, m, s in zip(mixture.weights, mixture.means, mixture.stds, strict=True):
        out += w * np.exp(-0.5 * ((x - m[0]) / s[0]) ** 2) / (s[0] * np.sqrt(2 * np.pi))
    return out


def plot_learned_prior(
    scenario: AbstractScenario,
    learned: np.ndarray,
    true_samples: np.ndarray,
    path: str | os.PathLike,
) -> Path:
    """The learned prior (`decode(z)`, `z ~ N(0, I)`) against the scenario's true mixture:
    goal samples side by side on the road (intersection), or histograms with the true
    density (a 1-D hidden parameter such as the highway's desired speed)."""
    learned, true_samples = np.asarray(learned), np.asarray(true_samples)
    mixture = scenario.hidden_prior
    names = scenario.hidden_names
    if learned.shape[1] == 2 and scenario.view == "road":
        fig, axes = plt.subplots(1, 2, figsize=(8.4, 3.9), sharey=True)
        for ax, samples, title, colour in (
            (axes[0], true_samples, "true prior (the data's mixture)", OPPONENT_COLOUR),
            (axes[1], learned, "learned prior", SAMPLE_COLOUR),
        ):
            draw_road(ax, scenario)
            ax.scatter(
                samples[:, 0],
                samples[:, 1],
                s=3,
                alpha=0.35,
                color=colour,
                label=f"{len(samples)} samples",
            )
            for k, mean in enumerate(mixture.means):
                ax.plot(*mean, "x", color="k", ms=7, label="true mixture means" if k == 0 else None)
            (x0, y0), (x1, y1) = scenario.goal_box
            pad = 0.25 * scenario.lane_width
            ax.set_xlim(x0 - pad, x1 + pad)
            ax.set_ylim(y0 - pad, y1 + pad)
            ax.set_title(title, fontsize=10)
            legend(ax)
    elif learned.shape[1] == 1:
        fig, ax = plt.subplots(figsize=(5.5, 3.4))
        (lo,), (hi,) = scenario.hidden_box
        bins = np.linspace(lo, hi, 61)
        ax.hist(
            learned[:, 0],
            bins=bins,
            density=True,
            color=SAMPLE_COLOUR,
            alpha=0.6,
            label=f"learned prior ({len(learned)} samples)",
        )
        if mixture is not None:
            x = np.linspace(lo, hi, 400)
            ax.plot(x, _mixture_density_1d(mixture, x), "k-", lw=1.5, label="true mixture")
        ax.set_xlabel(names[0])
        ax.set_ylabel("density")
        ax.legend(fontsize=8)
    else:
        raise ValueError(f"no prior plot for a {learned.shape[1]}-D hidden parameter")
    fig.tight_layout()
    return _save(fig, path, dpi=110)


def _contours(ax, samples: np.ndarray, box, bins: int = 80) -> None:
    """The 50% and 90% highest-density contours of a 2-D sample's histogram (lightly
    smoothed), so the exact posterior shows as outlines over the learned samples."""
    (x0, y0), (x1, y1) = box
    h, xe, ye = np.histogram2d(
        samples[:, 0], samples[:, 1], bins=bins, range=((x0, x1), (y0, y1)), density=True
    )
    kernel = np.array([0.25, 0.5, 0.25])
    for axis in (0, 1):
        h = np.apply_along_axis(lambda v: np.convolve(v, kernel, mode="same"), axis, h)
    flat = np.sort(h.ravel())[::-1]
    mass = np.cumsum(flat) / flat.sum()
    levels = sorted({flat[min(np.searchsorted(mass, q), len(flat) - 1)] for q in (0.9, 0.5)})
    if len(levels) < 1 or levels[-1] <= 0:
        return
    xc, yc = 0.5 * (xe[1:] + xe[:-1]), 0.5 * (ye[1:] + ye[:-1])
    ax.contour(xc, yc, h.T, levels=[v for v in levels if v > 0], colors="k", linewidths=0.8)


def plot_posterior_snapshots(
    scenario: AbstractScenario,
    states: np.ndarray,
    steps: Sequence[int],
    samples: Sequence[np.ndarray],
    truth: np.ndarray,
    path: str | os.PathLike,
    *,
    window: int,
    reference: Sequence[np.ndarray] | None = None,
) -> Path:
    """Posterior samples at several steps of one episode (the paper's snapshots).

    `states` `(S + 1, nx)` the episode; `samples[i]` `(n, d)` the posterior given the
    window that *ends* at `steps[i]` (observing states `steps[i] - window + 1 ..
    steps[i]`); `truth` `(d,)` the hidden parameter. Intersection: the road with both cars
    at that step, their paths so far, the samples and the true goal. 1-D hidden
    parameters: a histogram per step with the truth marked. `reference` (optional, same
    shapes): the exact posterior's samples, drawn as its 50% and 90% contours
    (intersection) or an outlined histogram.
    """
    states, truth = np.asarray(states), np.asarray(truth)
    n = len(steps)
    if scenario.view == "road":
        fig, axes = plt.subplots(1, n, figsize=(3.0 * n, 4.3), squeeze=False)
        r = scenario.vehicle_radius
        for i, (ax, step) in enumerate(zip(axes[0], steps, strict=True)):
            draw_road(ax, scenario, goal_box_label=None)
            ax.plot(states[: step + 1, 0], states[: step + 1, 1], color=EGO_COLOUR, lw=1)
            ax.plot(states[: step + 1, 4], states[: step + 1, 5], color=OPPONENT_COLOUR, lw=1)
            for j, colour in ((0, EGO_COLOUR), (4, OPPONENT_COLOUR)):
                ax.add_patch(Circle(states[step, j : j + 2], r, color=colour, alpha=0.8))
            s = np.asarray(samples[i])
            ax.scatter(s[:, 0], s[:, 1], s=2, color=SAMPLE_COLOUR, alpha=0.35)
            if reference is not None:
                _contours(ax, np.asarray(reference[i]), scenario.goal_box)
            ax.plot(*truth, "*", color="k", ms=11, mec="w")
            ax.set_title(_window_title(step, window), fontsize=10)
        handles = [
            Line2D([], [], ls="", marker="o", color=SAMPLE_COLOUR, label="posterior samples"),
            Line2D([], [], ls="", marker="*", color="k", ms=10, label="true goal"),
            Line2D([], [], color=EGO_COLOUR, label="ego"),
            Line2D([], [], color=OPPONENT_COLOUR, label="opponent"),
        ]
        if reference is not None:
            handles.insert(1, Line2D([], [], color="k", lw=1, label="exact posterior (50/90%)"))
        axes[0][0].legend(handles=handles, fontsize=7, loc="lower left")
    else:
        fig, axes = plt.subplots(1, n, figsize=(3.0 * n, 3.0), squeeze=False, sharey=True)
        (lo,), (hi,) = scenario.hidden_box
        bins = np.linspace(lo, hi, 41)
        for i, (ax, step) in enumerate(zip(axes[0], steps, strict=True)):
            ax.hist(
                np.asarray(samples[i])[:, 0],
                bins=bins,
                density=True,
                color=SAMPLE_COLOUR,
                alpha=0.7,
                label="posterior",
            )
            if reference is not None:
                ax.hist(
                    np.asarray(reference[i])[:, 0],
                    bins=bins,
                    density=True,
                    histtype="step",
                    color="k",
                    label="exact posterior",
                )
            ax.axvline(truth[0], color="k", ls="--", label="truth")
            ax.set_xlabel(scenario.hidden_names[0])
            ax.set_title(_window_title(step, window), fontsize=10)
        axes[0][0].set_ylabel("density")
        axes[0][0].legend(fontsize=7)
    fig.suptitle(f"posterior over the hidden parameter (windows of {window} steps)", fontsize=10)
    fig.tight_layout()
    return _save(fig, path, dpi=110)


def plot_likelihood_landscape(
    scenario: Intersection,
    points: np.ndarray,
    shape: tuple[int, int],
    nll: np.ndarray,
    truth: np.ndarray,
    path: str | os.PathLike,
) -> Path:
    """Negative log-likelihood over opponent goals for one window (the paper's
    maximum-likelihood landscape), `points` `(G, 2)` a grid of `shape`, `nll` `(G,)`
    (non-finite where the solve failed), the true goal marked."""
    points, nll = np.asarray(points), np.asarray(nll, dtype=float)
    fig, ax = plt.subplots(figsize=(5.2, 4.2))
    xs = points[:, 0].reshape(shape)
    ys = points[:, 1].reshape(shape)
    z = np.where(np.isfinite(nll), nll, np.nan).reshape(shape)
    mesh = ax.pcolormesh(xs, ys, z - np.nanmin(z), shading="nearest", cmap="viridis")
    fig.colorbar(mesh, ax=ax, label="negative log-likelihood (minus its minimum)")
    best = np.nanargmin(z)
    ax.plot(xs.ravel()[best], ys.ravel()[best], "o", color="w", mec="k", label="maximum likelihood")
    ax.plot(*truth, "*", color="r", ms=13, mec="w", label="true goal")
    ax.set_xlabel(scenario.hidden_names[0])
    ax.set_ylabel(scenario.hidden_names[1])
    ax.set_aspect("equal")
    ax.legend(fontsize=8, loc="lower left")
    fig.tight_layout()
    return _save(fig, path, dpi=110)


def plot_densities_1d(
    panels: Sequence[dict], path: str | os.PathLike, *, xlabel: str, range_: tuple[float, float]
) -> Path:
    """Side-by-side 1-D densities: each panel a dict with `title`, `samples` `(n,)` (a
    histogram), optional `curve` `(x, density)` with `curve_label`, optional `truth`
    (a dashed line) and optional `note` (text in the corner)."""
    fig, axes = plt.subplots(1, len(panels), figsize=(4.0 * len(panels), 3.2), squeeze=False)
    bins = np.linspace(*range_, 61)
    for ax, p in zip(axes[0], panels, strict=True):
        ax.hist(
            np.asarray(p["samples"]).ravel(),
            bins=bins,
            density=True,
            color=SAMPLE_COLOUR,
            alpha=0.6,
            label=p.get("samples_label", "samples"),
        )
        if p.get("curve") is not None:
            x, density = p["curve"]
            ax.plot(x, density, "k-", lw=1.4, label=p.get("curve_label", "exact"))
        if p.get("truth") is not None:
            ax.axvline(float(p["truth"]), color="r", ls="--", lw=1.2, label="truth")
        if p.get("note"):
            ax.text(0.02, 0.97, p["note"], transform=ax.transAxes, va="top", fontsize=7)
        ax.set_xlim(*range_)
        ax.set_xlabel(xlabel)
        ax.set_title(p["title"], fontsize=9)
        ax.legend(fontsize=7, loc="upper right")
    axes[0][0].set_ylabel("density")
    fig.tight_layout()
    return _save(fig, path, dpi=110)
