"""Each training episode's hidden parameters, estimated from the whole episode.

Why. A window of 15 steps barely pins the intersection goal's along-track coordinate: a
car drives at its speed limit whatever its goal until it brakes for it (docs/belief.md).
A prior learned from windows scored one at a time (the paper's ELBO, or EM over windows)
is set along the road by the few windows that see the braking, slowly and with their
bias. All windows of an episode share one goal, and the episode as a whole shows where
the car stopped. The one-step-ahead prediction from the true states does not see it
either (measured: a straight-on goal's along-road coordinate pinned to a standard
deviation of 0.12 to 0.5 per episode): the velocity is not observed, and one step of a
changed acceleration moves the position by `a dt^2`, a tenth of the sensor noise. The
closed loop does see it: replayed from the episode's initial state with another goal,
the whole trajectory moves (60 to 100 nats for 0.05 along the road), and the episode
pins its goal to about 0.005.

What. `fit_episodes` replays each episode in closed loop (`simulate`: receding-horizon
play, as the data were made) from its true initial state with candidate hidden
parameters, and minimises the negative log-likelihood of its observed windows
`0.5 sum ((y - y_hat(theta)) / sigma)^2` over `theta` in the hidden box by
Levenberg-Marquardt (Gauss-Newton with an adaptive damping per episode), the Jacobian by
forward differences (the replays of `theta + h e_j` run in the same batch), from the
best of a grid of starts. The Gauss-Newton curvature `J^T J / sigma^2` gives each
estimate's covariance (a Laplace approximation of the likelihood alone: no prior enters).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ...scenarios import AbstractScenario
from ...simulation import simulate
from ..belief._data import Windows
from ._deconvolve import kmeans


class EpisodeTiles(eqx.Module):
    """Episodes whose observation windows tile their steps once each (leading axis `E`).

    Attributes:
        episodes: `(E,)` episode ids.
        initial_states: `(E, nx)` each episode's true initial state.
        known: `(E, P)` each episode's flat game parameters (the hidden part unused).
        observations: `(E, n, k)` the `n` windows starting at steps `0, W, 2W, ...`.
        starts: `(n,)` their first steps.
        truth: `(E, d)` each episode's hidden parameter (evaluation only).
    """

    episodes: np.ndarray
    initial_states: np.ndarray
    known: np.ndarray
    observations: np.ndarray
    starts: np.ndarray
    truth: np.ndarray


def episode_tiles(windows: Windows, window: int) -> EpisodeTiles:
    """The episodes of `windows` with their windows that start at a multiple of `window`
    steps (they cover each step once). An episode missing one of them (a window with a
    failed simulation step, left out by `load_windows`) is left out: its replay would
    pass a step where the data did not play the equilibrium."""
    tiled = windows.start % window == 0
    if not np.any(tiled):
        raise ValueError(f"episode_tiles: no window starts at a multiple of {window}")
    starts = np.unique(windows.start[tiled])
    keep = []
    for e in np.unique(windows.episode):
        rows = np.nonzero((windows.episode == e) & tiled)[0]
        if len(rows) == len(starts):
            keep.append(rows[np.argsort(windows.start[rows])])
    if not keep:
        raise ValueError("episode_tiles: no episode has all its tiling windows")
    rows = np.stack(keep)  # (E, n)
    return EpisodeTiles(
        episodes=windows.episode[rows[:, 0]],
        initial_states=windows.initial_states[rows[:, 0]],
        known=windows.known[rows[:, 0]],
        observations=windows.observations[rows],
        starts=starts,
        truth=windows.truth[rows[:, 0]],
    )


class EpisodeEstimates(eqx.Module):
    """What `fit_episodes` returns (leading axis `E` episodes).

    Attributes:
        episodes: `(E,)` episode ids.
        estimates: `(E, d)` the maximum-likelihood hidden parameters in the box.
        covariances: `(E, d, d)` the inverse Gauss-Newton curvature at the estimate
            (`(J^T J / sigma^2)^-1`, regularised where the data do not pin a direction).
        nll: `(E,)` negative log-likelihood at the estimate (without the constant).
        used: `(E,)` the replay at the estimate had no failed step (an episode whose
            replays all failed keeps an infinite `nll`: leave it out).
        fitted: `(E,)` used, and its misfit within `misfit` standard deviations of the
            noise's chi-square (`fit_episodes`): the estimates to trust.
        history: mean negative log-likelihood per episode after the starts and after
            each iteration.
    """

    episodes: np.ndarray
    estimates: np.ndarray
    covariances: np.ndarray
    nll: np.ndarray
    used: np.ndarray
    fitted: np.ndarray
    history: list


def _replay_nll(scenario, tiles, theta, noise, chunk, devices=None):
    """`(E, R)` residuals `(y - y_hat) / sigma` of each episode replayed with `theta`
    `(E, d)`, and `(E,)` whether the replay had no failed step."""
    e, n, k = tiles.observations.shape
    window = scenario.horizon
    steps = int(tiles.starts[-1]) + window
    idx = tiles.starts[:, None] + 1 + np.arange(window)[None]  # (n, W) observed states
    out_r, out_ok = [], []
    chunk = min(chunk, e)
    for a in range(0, e, chunk):
        sel = np.arange(a, a + chunk) % e  # the last chunk wraps round: one compiled shape
        params = jax.vmap(scenario.with_hidden)(
            jnp.asarray(tiles.known[sel]), jnp.asarray(theta[sel])
        )
        x0 = jnp.asarray(tiles.initial_states[sel])
        batch = simulate(scenario, x0, params, steps=steps, devices=devices)
        obs = np.asarray(jax.vmap(scenario.observe)(batch.states))  # (c, S + 1, k / W)
        pred = obs[:, idx].reshape(len(sel), n, -1)
        r = (tiles.observations[sel] - pred) / noise
        ok = ~np.asarray(batch.failures).any(axis=1) & np.all(np.isfinite(r), axis=(1, 2))
        m = min(chunk, e - a)
        out_r.append(r.reshape(len(sel), -1)[:m])
        out_ok.append(ok[:m])
    return np.concatenate(out_r), np.concatenate(out_ok)


def _take(tiles: EpisodeTiles, idx: np.ndarray) -> EpisodeTiles:
    """The episodes `idx` (repeats allowed) of `tiles`."""
    return EpisodeTiles(
        tiles.episodes[idx],
        tiles.initial_states[idx],
        tiles.known[idx],
        tiles.observations[idx],
        tiles.starts,
        tiles.truth[idx],
    )


def _mean_finite(x: np.ndarray) -> float:
    ok = np.isfinite(x)
    return float(np.mean(x[ok])) if np.any(ok) else float("inf")


def _check_fit(scenario, tiles, noise, grid, iterations, chunk, restarts, step) -> np.ndarray:
    """`fit_episodes`' arguments checked (a `ValueError` naming the bad one); the noise
    per window entry `(k,)`."""
    for name, v in (("grid", grid), ("iterations", iterations), ("chunk", chunk)):
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise ValueError(f"fit_episodes: {name} must be a positive integer, got {v!r}")
    if isinstance(restarts, bool) or not isinstance(restarts, int) or restarts < 0:
        raise ValueError(f"fit_episodes: restarts must be an integer >= 0, got {restarts!r}")
    if not 0 < step < 0.5:
        raise ValueError(f"fit_episodes: step must be in (0, 0.5), got {step}")
    n_ep = len(tiles.episodes)
    nx = scenario.game().state_dim
    window = scenario.horizon
    if (
        tiles.initial_states.shape != (n_ep, nx)
        or tiles.observations.ndim != 3
        or tiles.observations.shape[:2] != (n_ep, len(tiles.starts))
        or len(tiles.known) != n_ep
    ):
        raise ValueError(
            f"fit_episodes: tiles of {n_ep} episodes need initial states ({n_ep}, {nx}) and "
            f"observations ({n_ep}, {len(tiles.starts)}, k), got "
            f"{tiles.initial_states.shape} and {tiles.observations.shape}"
        )
    if tiles.observations.shape[2] % window:
        raise ValueError(
            f"fit_episodes: windows of {tiles.observations.shape[2]} numbers do not split "
            f"into the scenario's {window} steps"
        )
    k = tiles.observations.shape[2]
    noise = np.broadcast_to(np.asarray(noise, np.float64), (k,))
    if not np.all(noise > 0):
        raise ValueError("fit_episodes: the noise must be positive")
    return noise


def fit_episodes(
    scenario: AbstractScenario,
    tiles: EpisodeTiles,
    noise: Float[Array, " k"] | float,
    *,
    grid: int = 3,
    iterations: int = 6,
    step: float = 1e-3,
    restarts: int = 4,
    misfit: float = 6.0,
    chunk: int = 256,
    progress=None,
    devices=None,
) -> EpisodeEstimates:
    """Maximum-likelihood hidden parameters of each episode under its closed-loop replay,
    and their covariances (module docstring).

    Args:
        scenario: the scenario the data were simulated in (its `simulate` closed loop).
        tiles: `episode_tiles` of the data.
        noise: the sensor noise `sigma` (standard deviation of each observed number, or
            one per window entry `(k,)`; observation units).
        grid: starts per hidden dimension (`grid^d` cell centres of the hidden box; the
            best one per episode starts the descent).
        iterations: Levenberg-Marquardt iterations; each replays every episode `d + 1`
            times (the proposal and its forward differences).
        step: the forward-difference step, as a fraction of the box's width.
        restarts, misfit: episodes whose fit stays `misfit` standard deviations of the
            chi-square above the noise's expected misfit (or whose replay failed) start
            again from `restarts` centres of the well-fitted estimates (0: no restarts).
        chunk: episodes replayed together.
        progress: called as `progress(iteration, mean_nll)` after the starts (iteration
            0), after each iteration, and after the restarts (`iterations + 1`).
        devices: the replays' solves are split over these devices (`simulate`).
    """
    lower, upper = (np.asarray(b, np.float64) for b in scenario.hidden_box)
    d = lower.shape[0]
    n_ep = len(tiles.episodes)
    noise = _check_fit(scenario, tiles, noise, grid, iterations, chunk, restarts, step)
    k = len(noise)
    h = step * (upper - lower)

    def evaluate(idx, theta):
        # Episodes `idx` at `theta` and their d forward differences, replayed in one
        # batch; differences step inwards at the box's upper edge.
        m = len(idx)
        sign = np.where(theta + h > upper, -1.0, 1.0)
        points = [theta] + [theta + np.eye(d)[j] * (sign * h) for j in range(d)]
        tiled = _take(tiles, np.tile(idx, d + 1))
        r, ok = _replay_nll(scenario, tiled, np.concatenate(points), noise, chunk, devices)
        r, ok = r.reshape(d + 1, m, -1), ok.reshape(d + 1, m)
        # y_hat(theta + h) - y_hat(theta) = -(r_j - r_0) sigma: J / sigma per column.
        jac = -(r[1:] - r[0]) / (sign * h).T[:, :, None]  # (d, m, R)
        nll = np.where(ok[0], 0.5 * np.sum(r[0] ** 2, axis=1), np.inf)
        return nll, jac.transpose(1, 2, 0), r[0], ok.all(0)

    def score(idx, points):
        # (len(points), len(idx)) -log-likelihood of every start for every episode.
        out = np.empty((len(points), len(idx)))
        sub = _take(tiles, idx)
        for i, p0 in enumerate(points):
            p0s = np.broadcast_to(p0, (len(idx), d))
            r, ok = _replay_nll(scenario, sub, p0s, noise, chunk, devices)
            out[i] = np.where(ok, 0.5 * np.sum(r**2, axis=1), np.inf)
        return out

    def descend(idx, theta, report):
        nll, jac, r, ok = evaluate(idx, theta)
        if report:
            history.append(_mean_finite(nll))
            if progress is not None:
                progress(0, history[-1])
        damping = np.full(len(idx), 1e-3)
        for it in range(iterations):
            hess = np.einsum("erj,erk->ejk", jac, jac)
            grad = np.einsum("erj,er->ej", jac, r)
            scale = np.maximum(np.einsum("ejj->ej", hess), 1e-12)
            a = hess + (damping[:, None] * scale)[:, :, None] * np.eye(d)
            delta = np.linalg.solve(a, grad[..., None])[..., 0]
            proposal = np.clip(theta + delta, lower, upper)
            nll_p, jac_p, r_p, ok_p = evaluate(idx, proposal)
            better = nll_p < nll
            theta = np.where(better[:, None], proposal, theta)
            nll = np.where(better, nll_p, nll)
            jac = np.where(better[:, None, None], jac_p, jac)
            r = np.where(better[:, None], r_p, r)
            ok = np.where(better, ok_p, ok)
            damping = np.clip(np.where(better, damping / 3, damping * 4), 1e-9, 1e6)
            if report:
                history.append(_mean_finite(nll))
                if progress is not None:
                    progress(it + 1, history[-1])
        return theta, nll, jac, ok

    history: list[float] = []
    cells = (np.arange(grid) + 0.5) / grid
    axes = [lo + (hi - lo) * cells for lo, hi in zip(lower, upper, strict=True)]
    starts = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, d)
    everyone = np.arange(n_ep)
    theta = starts[np.argmin(score(everyone, starts), axis=0)]
    theta, nll, jac, ok = descend(everyone, theta, True)

    # Restarts. A misfit far beyond the noise (the chi-square's mean plus `misfit`
    # standard deviations), or a replay that failed, means the descent stalled in another
    # basin (a replay with another order of passing, say). Those episodes start again
    # from the centres of the well-fitted estimates (k-means): where the others' goals
    # are is a far better start than a grid cell.
    n_res = tiles.observations.shape[1] * k
    cut = 0.5 * n_res + misfit * np.sqrt(0.5 * n_res)
    bad = ~ok | (nll > cut)
    good = ~bad
    if restarts > 0 and bad.any() and good.any():
        centres = kmeans(theta[good], min(restarts, int(good.sum())), np.random.default_rng(0))
        idx = np.nonzero(bad)[0]
        theta2 = centres[np.argmin(score(idx, centres), axis=0)]
        theta2, nll2, jac2, ok2 = descend(idx, theta2, False)
        won = (nll2 < nll[idx]) | (ok2 & ~ok[idx])
        theta[idx[won]], nll[idx[won]], ok[idx[won]] = theta2[won], nll2[won], ok2[won]
        jac[idx[won]] = jac2[won]
        history.append(_mean_finite(nll))
        if progress is not None:
            progress(iterations + 1, history[-1])
    hess = np.einsum("erj,erk->ejk", jac, jac)
    # A direction the data do not pin gets about the box's width as its standard deviation.
    cov = np.linalg.inv(hess + np.diag(1.0 / (upper - lower) ** 2))
    return EpisodeEstimates(
        episodes=tiles.episodes,
        estimates=theta,
        covariances=cov,
        nll=nll,
        used=ok,
        fitted=ok & (nll <= cut),
        history=history,
    )
