"""The plain view (`AbstractScenario.view = "plain"`): pictures of any scenario, from
its game and hidden parameter alone. Why plain: a user's scenario has no road or lane
to draw, but every scenario has players whose states move over the steps and a hidden
parameter in a box; these are what the figures show."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.lines import Line2D

from ..scenarios import AbstractScenario
from ._intersection import EGO_COLOUR, OPPONENT_COLOUR

VIEWS = ("plain", "road", "lane")
PLAYER_COLOURS = (EGO_COLOUR, OPPONENT_COLOUR, "#2ca02c", "#9467bd")
STYLES = ("-", "--", ":", "-.")  # the components of a player's state, in order


def check_view(scenario: AbstractScenario) -> None:
    """Refuse a `view` that no figure knows, naming it."""
    if scenario.view not in VIEWS:
        raise ValueError(
            f"{type(scenario).__name__}.view: unknown view {scenario.view!r} "
            f"(known: {', '.join(VIEWS)})"
        )


def _player_name(i: int) -> str:
    return ("ego", "opponent")[i] if i < 2 else f"player {i}"


def _time(scenario: AbstractScenario, n: int) -> tuple[np.ndarray, str]:
    """Times of `n` states: seconds when the scenario has a time step `dt`, else steps."""
    dt = getattr(scenario, "dt", None)
    if isinstance(dt, int | float) and not isinstance(dt, bool) and dt > 0:
        return np.arange(n) * float(dt), "time [s]"
    return np.arange(n, dtype=float), "step"


def _state_lines(ax, scenario: AbstractScenario, states: np.ndarray, upto: int | None = None):
    """Every player's state components over the steps (colour: player, style: component);
    returns the lines."""
    t, _ = _time(scenario, len(states))
    cuts = np.cumsum((0,) + tuple(scenario.game().state_dims))
    lines = []
    for i, (a, b) in enumerate(zip(cuts[:-1], cuts[1:], strict=True)):
        for j in range(a, b):
            (line,) = ax.plot(
                t[:upto],
                states[:upto, j],
                STYLES[(j - a) % len(STYLES)],
                color=PLAYER_COLOURS[i % len(PLAYER_COLOURS)],
                lw=1.4,
                label=f"{_player_name(i)} x[{j - a}]",
            )
            lines.append(line)
    return lines


def plain_episode(scenario: AbstractScenario, states: np.ndarray, params, title: str):
    """One episode `(S + 1, nx)`: every state component over time, and the hidden
    parameter's true value in the title's line below (the figure, not yet saved)."""
    check_view(scenario)
    fig, ax = plt.subplots(figsize=(6.0, 3.8))
    _state_lines(ax, scenario, states)
    ax.set_xlabel(_time(scenario, len(states))[1])
    ax.set_ylabel("state")
    ax.legend(fontsize=7, ncol=2)
    ax.grid(alpha=0.3)
    truth = np.ravel(np.asarray(scenario.truth(params)))
    hidden = ", ".join(f"{n} = {v:.3g}" for n, v in zip(scenario.hidden_names, truth, strict=False))
    ax.set_title(f"{title}\ntrue {hidden}" if title else f"true {hidden}", fontsize=10)
    return fig


def plain_prior(scenario: AbstractScenario, samples: np.ndarray):
    """Samples `(n, d)` of the hidden parameter: a histogram (d = 1), a scatter over
    `hidden_box` (d = 2), or a histogram per component; the prior's mixture means
    marked where the scenario has a `hidden_prior`."""
    check_view(scenario)
    samples = np.asarray(samples)
    d = samples.shape[1]
    names = scenario.hidden_names
    prior = scenario.hidden_prior
    means = np.asarray(prior.means) if prior is not None else np.zeros((0, d))
    label = f"{len(samples)} prior samples"
    if d == 2:
        fig, ax = plt.subplots(figsize=(4.6, 4.2))
        ax.scatter(samples[:, 0], samples[:, 1], s=4, color=OPPONENT_COLOUR, alpha=0.4, label=label)
        if len(means):
            ax.plot(means[:, 0], means[:, 1], "x", color="k", ms=8, label="mixture means")
        (x0, y0), (x1, y1) = scenario.hidden_box
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
        ax.set_xlabel(names[0])
        ax.set_ylabel(names[1])
        ax.legend(fontsize=8)
    else:
        fig, axes = plt.subplots(1, d, figsize=(4.6 * d, 3.2), squeeze=False)
        lo, hi = scenario.hidden_box
        for k, ax in enumerate(axes[0]):
            bins = np.linspace(lo[k], hi[k], 41)
            ax.hist(samples[:, k], bins=bins, color=OPPONENT_COLOUR, alpha=0.7, label=label)
            for m, mean in enumerate(means[:, k] if len(means) else ()):
                ax.axvline(
                    mean, color="k", ls="--", lw=1, label="mixture means" if m == 0 else None
                )
            ax.set_xlabel(names[k])
            ax.set_ylabel("samples")
            ax.legend(fontsize=8)
        ax = axes[0][0]
    ax.set_title(f"{scenario.name}: hidden-parameter prior", fontsize=10)
    return fig


def plain_frames(scenario: AbstractScenario, states: np.ndarray, plans: np.ndarray, params):
    """An animation's figure and frame function: the state components so far (solid)
    and each step's planned states (the equilibrium its solve predicted, thin)."""
    check_view(scenario)
    fig, ax = plt.subplots(figsize=(6.0, 3.8))
    t, unit = _time(scenario, len(states))
    dt = t[1] - t[0] if len(t) > 1 else 1.0
    lines = _state_lines(ax, scenario, states, upto=1)
    planned = [ax.plot([], [], ":", color=line.get_color(), lw=0.9, alpha=0.8)[0] for line in lines]
    ax.set_xlim(0, t[-1] + scenario.horizon * dt)
    values = np.concatenate([states.ravel(), plans.ravel()]) if plans.size else states.ravel()
    pad = 0.05 * (np.ptp(values) or 1.0)
    ax.set_ylim(values.min() - pad, values.max() + pad)
    ax.set_xlabel(unit)
    ax.set_ylabel("state")
    plan = Line2D([], [], ls=":", color="grey", lw=0.9, label="planned (each step)")
    ax.legend(handles=[*ax.get_legend_handles_labels()[0], plan], fontsize=7, ncol=2)
    ax.grid(alpha=0.3)
    label = ax.text(0.02, 0.98, "", transform=ax.transAxes, va="top", fontsize=8)
    fig.tight_layout()

    def frame(k):
        for j, line in enumerate(lines):
            line.set_data(t[: k + 1], states[: k + 1, j])
            if k < len(plans):
                planned[j].set_data(t[k] + np.arange(len(plans[k])) * dt, plans[k][:, j])
        label.set_text(f"{unit.split()[0]} {t[k]:g}")
        return [*lines, *planned, label]

    return fig, frame
