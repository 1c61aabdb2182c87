"""Pictures of simulated episodes and of goal priors."""

from __future__ import annotations

import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.animation import FuncAnimation, PillowWriter  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Circle, Rectangle  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

from .._io import atomic_path  # noqa: E402
from ..scenarios import AbstractScenario, Highway, Intersection  # noqa: E402
from ._intersection import (  # noqa: E402
    EGO_COLOUR,
    OPPONENT_COLOUR,
    draw_road,
    legend,
    start_end_handles,
)
from ._layout import fit_titles  # noqa: E402
from ._plain import plain_episode, plain_frames, plain_prior  # noqa: E402


def _save(fig, path: str | os.PathLike, **kwargs) -> Path:
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format="png", **kwargs)
    finally:
        plt.close(fig)
    return Path(path)


def plot_episode(
    scenario: AbstractScenario,
    states: np.ndarray,
    params,
    path: str | os.PathLike,
    *,
    title: str = "",
) -> Path:
    """One episode, drawn by the scenario's `view`: the road with both trajectories and
    goals (`"road"`, the intersection), speeds and gap over time (`"lane"`, the
    highway), or every state component over time (`"plain"`, any scenario). `states`
    is `(S + 1, nx)`."""
    states = np.asarray(states)
    if scenario.view == "road":
        fig, ax = plt.subplots(figsize=(4.2, 5.6))
        draw_road(ax, scenario)
        for sl, colour, label in (
            (slice(0, 2), EGO_COLOUR, "ego"),
            (slice(4, 6), OPPONENT_COLOUR, "opponent"),
        ):
            xy = states[:, sl]
            ax.plot(xy[:, 0], xy[:, 1], "-", color=colour, lw=1.8, label=label)
            ax.add_patch(Circle(xy[0], scenario.vehicle_radius, color=colour, alpha=0.3))
            ax.add_patch(Circle(xy[-1], scenario.vehicle_radius, fill=False, color=colour))
        goals = np.asarray(params)
        ax.plot(*goals[0], "*", color=EGO_COLOUR, ms=12, label="ego goal")
        ax.plot(*goals[1], "*", color=OPPONENT_COLOUR, ms=12, label="opponent goal")
        legend(ax, start_end_handles())
        ax.set_title(title, fontsize=10)
    elif scenario.view == "lane":
        t = np.arange(len(states)) * scenario.dt
        fig, (a1, a2) = plt.subplots(2, 1, figsize=(6, 5), sharex=True)
        speeds = np.asarray(params)
        a1.plot(t, states[:, 1], color=EGO_COLOUR, label="front (ego)")
        a1.plot(t, states[:, 3], color=OPPONENT_COLOUR, label="rear")
        a1.axhline(speeds[0], color=EGO_COLOUR, ls=":", lw=1, label="front's desired speed")
        a1.axhline(speeds[1], color=OPPONENT_COLOUR, ls=":", lw=1, label="rear's desired speed")
        a1.set_ylabel("speed [m/s]")
        a1.legend(fontsize=8)
        a2.plot(t, states[:, 0] - states[:, 2], color="k", label="gap")
        a2.axhline(scenario.min_gap, color="grey", ls="--", lw=1, label="minimum gap")
        a2.set_ylabel("gap [m]")
        a2.set_xlabel("time [s]")
        a2.legend(fontsize=8)
        a1.set_title(title, fontsize=10)
    else:
        fig = plain_episode(scenario, states, params, title)  # the scenario's `view`
    fit_titles(fig)  # a long title wraps instead of running off both edges
    return _save(fig, path, dpi=110)


def plot_goal_prior(
    scenario: AbstractScenario, samples: np.ndarray, path: str | os.PathLike
) -> Path:
    """The hidden-parameter prior with samples, by the scenario's `view`: goals on the
    road (`"road"`), a histogram of desired speeds (`"lane"`), or a histogram or
    scatter over `hidden_box` (`"plain"`)."""
    samples = np.asarray(samples)
    if scenario.view == "road":
        fig, ax = plt.subplots(figsize=(4.2, 5.6))
        draw_road(ax, scenario)
        ax.scatter(
            samples[:, 0],
            samples[:, 1],
            s=4,
            color=OPPONENT_COLOUR,
            alpha=0.4,
            label=f"{len(samples)} prior samples",
        )
        prior = scenario.goal_prior
        for k, (mean, name) in enumerate(zip(prior.means, prior.names, strict=True)):
            ax.plot(*mean, "x", color="k", ms=8, label="mixture means" if k == 0 else None)
            ax.annotate(name, mean, textcoords="offset points", xytext=(4, 6), fontsize=8)
        legend(ax)
        ax.set_title("opponent goal prior", fontsize=10)
    elif scenario.view == "lane":
        fig, ax = plt.subplots(figsize=(5, 3.2))
        ax.hist(
            samples[:, 0],
            bins=40,
            color=OPPONENT_COLOUR,
            alpha=0.7,
            label=f"{len(samples)} prior samples",
        )
        prior = scenario.speed_prior
        for k, (mean, name) in enumerate(zip(prior.means, prior.names, strict=True)):
            ax.axvline(mean[0], color="k", ls="--", lw=1, label="mixture means" if k == 0 else None)
            ax.annotate(
                name,
                (mean[0], 1),
                xycoords=("data", "axes fraction"),
                textcoords="offset points",
                xytext=(3, -12),
                fontsize=8,
            )
        ax.yaxis.set_major_locator(MaxNLocator(integer=True))  # counts
        ax.set_xlabel("rear car's desired speed [m/s]")
        ax.set_ylabel("samples")
        ax.legend(fontsize=8, loc="center")
        ax.set_title("desired-speed prior", fontsize=10)
    else:
        fig = plain_prior(scenario, samples)
    fig.tight_layout()
    return _save(fig, path, dpi=110)


def animate_episode(
    scenario: AbstractScenario,
    states: np.ndarray,
    plans: np.ndarray,
    params,
    path: str | os.PathLike,
    *,
    fps: int = 10,
) -> Path:
    """GIF of an episode with both agents' planned trajectories at every step: the cars
    on the intersection (`view = "road"`), the two cars on the highway lane with their
    speeds (`"lane"`), or the state components over time (`"plain"`).

    `states (S + 1, nx)`, `plans (S, T + 1, nx)` (the equilibrium trajectories each step's
    solve predicted, from `simulate(..., record_plans=True)`).
    """
    states, plans, params = np.asarray(states), np.asarray(plans), np.asarray(params)
    if scenario.view == "road":
        fig, frame = _intersection_frames(scenario, states, plans, params)
    elif scenario.view == "lane":
        fig, frame = _highway_frames(scenario, states, plans, params)
    else:
        fig, frame = plain_frames(scenario, states, plans, params)
    anim = FuncAnimation(fig, frame, frames=len(states), blit=False)
    try:
        with atomic_path(path) as tmp:
            anim.save(str(tmp), writer=PillowWriter(fps=fps))
    finally:
        plt.close(fig)
    return Path(path)


def _plan_handle() -> Line2D:
    return Line2D([], [], ls="--", color="grey", lw=1.0, label="planned paths (each step)")


def _intersection_frames(scenario: Intersection, states, plans, goals):
    fig, ax = plt.subplots(figsize=(4.2, 5.6))
    draw_road(ax, scenario)
    ax.plot(*goals[0], "*", color=EGO_COLOUR, ms=12, label="ego goal")
    ax.plot(*goals[1], "*", color=OPPONENT_COLOUR, ms=12, label="opponent goal")
    cars, tracks, plan_lines = [], [], []
    for colour, name in ((EGO_COLOUR, "ego"), (OPPONENT_COLOUR, "opponent")):
        cars.append(ax.add_patch(Circle((0, 0), scenario.vehicle_radius, color=colour, alpha=0.6)))
        tracks.append(ax.plot([], [], "-", color=colour, lw=1.2, label=name)[0])
        plan_lines.append(ax.plot([], [], "--", color=colour, lw=1.0, alpha=0.8)[0])
    legend(ax, [_plan_handle()])
    label = ax.text(0.02, 0.98, "", transform=ax.transAxes, va="top", fontsize=8)
    sl = (slice(0, 2), slice(4, 6))

    def frame(k):
        for i in range(2):
            xy = states[: k + 1, sl[i]]
            cars[i].center = tuple(xy[-1])
            tracks[i].set_data(xy[:, 0], xy[:, 1])
            if k < len(plans):
                p = plans[k][:, sl[i]]
                plan_lines[i].set_data(p[:, 0], p[:, 1])
        label.set_text(f"t = {k * scenario.dt:.1f} s")
        return [*cars, *tracks, *plan_lines, label]

    return fig, frame


CAR_LENGTH, CAR_WIDTH, LANE_WIDTH = 4.0, 1.8, 3.7  # metres, for the highway picture


def _highway_frames(scenario: Highway, states, plans, speeds):
    """Top: the lane around the two cars (the view follows them) with each car's planned
    positions; bottom: speeds so far, planned speeds and desired speeds."""
    fig, (lane, speed) = plt.subplots(
        2, 1, figsize=(6.4, 4.6), gridspec_kw={"height_ratios": [1, 2]}
    )
    t = np.arange(len(states)) * scenario.dt
    pos = (0, 2)  # front (ego) and rear positions in the joint state
    lo, hi = states[:, pos].min() - 50, states[:, pos].max() + 50
    lane.axhspan(-LANE_WIDTH / 2, LANE_WIDTH / 2, color="#d9d9d9", zorder=0)
    for y in (-LANE_WIDTH / 2, LANE_WIDTH / 2):
        lane.plot([lo, hi], [y, y], color="#555555", lw=1.2, zorder=1)
    ticks = np.arange(np.floor(lo / 10) * 10, hi, 10.0)
    lane.plot(ticks, np.zeros_like(ticks), "|", color="white", ms=6, zorder=1)  # 10 m marks
    lane.set_ylim(-LANE_WIDTH, LANE_WIDTH)
    lane.set_yticks([])
    lane.set_xlabel("position along the lane [m]", fontsize=8)
    lane.tick_params(labelsize=7)
    cars, plan_marks, speed_lines, plan_speeds = [], [], [], []
    offsets = (0.25 * CAR_WIDTH, -0.25 * CAR_WIDTH)  # the two cars' plans side by side
    names = ("front (ego)", "rear")
    for i, colour in enumerate((EGO_COLOUR, OPPONENT_COLOUR)):
        car = Rectangle((0, -CAR_WIDTH / 2), CAR_LENGTH, CAR_WIDTH, color=colour, alpha=0.8)
        cars.append(lane.add_patch(car))
        plan_marks.append(
            lane.plot([], [], "--.", color=colour, ms=3, lw=0.8, alpha=0.9, zorder=3)[0]
        )
        speed_lines.append(speed.plot([], [], "-", color=colour, lw=1.5, label=names[i])[0])
        plan_speeds.append(speed.plot([], [], "--", color=colour, lw=1.0, alpha=0.8)[0])
        speed.axhline(
            speeds[i],
            color=colour,
            ls=":",
            lw=1,
            label=f"{names[i].split()[0]}'s desired speed",
        )
    speed.set_xlim(0, t[-1] + scenario.horizon * scenario.dt)
    v = np.concatenate([states[:, [1, 3]].ravel(), plans[..., [1, 3]].ravel(), speeds])
    speed.set_ylim(min(0.0, v.min()) - 0.5, v.max() + 1.0)
    speed.set_xlabel("time [s]", fontsize=8)
    speed.set_ylabel("speed [m/s]", fontsize=8)
    speed.tick_params(labelsize=7)
    speed.legend(handles=[*speed.get_legend_handles_labels()[0], _plan_handle()], fontsize=7)
    label = lane.text(0.01, 0.95, "", transform=lane.transAxes, va="top", fontsize=8)
    fig.tight_layout()

    def frame(k):
        x = states[k]
        centre = 0.5 * (x[0] + x[2])
        half = max(25.0, 0.5 * (x[0] - x[2]) + 3 * CAR_LENGTH)
        lane.set_xlim(centre - half, centre + half)
        for i, p in enumerate(pos):
            cars[i].set_x(x[p] - CAR_LENGTH / 2)
            speed_lines[i].set_data(t[: k + 1], states[: k + 1, p + 1])
            if k < len(plans):
                plan = plans[k]
                plan_marks[i].set_data(plan[:, p], np.full(len(plan), offsets[i]))
                plan_speeds[i].set_data(t[k] + np.arange(len(plan)) * scenario.dt, plan[:, p + 1])
        label.set_text(f"t = {t[k]:.1f} s, gap {x[0] - x[2]:.1f} m (min {scenario.min_gap:g})")
        return [*cars, *plan_marks, *speed_lines, *plan_speeds, label]

    return fig, frame
