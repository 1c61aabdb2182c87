"""Exact Bayesian reference posteriors over the hidden game parameters, on a grid.

For one window (raw observation `y`, initial state `x0`, known parameters) the posterior
over the hidden parameter `theta` `(d,)` is

    p(theta | y)  ∝  p(theta) exp(-0.5 sum(((y - y_hat(theta)) / sigma)^2)),

with `y_hat(theta)` the predicted observation (`GameObservationModel.predict`) and `sigma`
the model's observation noise (`StructuredVAE.noise_std`): the very likelihood the VAE is
trained with (`negative_elbo`, same dropped constants), and `p` the
scenario's true prior (`hidden_prior`, a `GoalMixture`). For `d = 1` or `2` it is computed
by brute force on a regular grid of cell centres over the prior's box, one game solve per
cell: the only approximation is the grid (the density is taken constant on each cell).
Learned posteriors are compared with it by the sample metrics of `_metrics.py`.

Solves are batched and warm-started along the grid, because neighbouring goals have
nearby equilibria (a few Newton steps apart): in 2-D one grid column per batched solve
(all points along axis 1 for one axis-0 value), each member started from its neighbour's
equilibrium in the previous column; in 1-D the grid is cut into strided chunks (chunk `c`
holds points `c, c + C, c + 2C, ...`) so that each member's predecessor is again its grid
neighbour. The first column or chunk starts from zeros. Every batched solve has the same
width (padded) and is one `eqx.filter_jit` call: one compilation per width (and scenario),
whatever the grid's length or the window. An `active` mask leaves cells out (their
log-likelihood is `-inf`): in 2-D a column solves only its active cells, packed in row
order (member `j` is then the column's `j`-th active cell, near the previous column's).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int, PRNGKeyArray

from ...scenarios import GoalMixture
from ..belief._likelihood import Batch, GameObservationModel

CACHE_VERSION = 2


class ReferenceCacheError(ValueError):
    """A reference cache file that belongs to other settings, or cannot be read."""


# ---- the grid ----------------------------------------------------------------------------
def _grid(box, size) -> tuple[np.ndarray, np.ndarray, tuple[int, ...]]:
    lower, upper = (np.asarray(b, dtype=np.float64).reshape(-1) for b in box)
    d = lower.shape[0]
    if d not in (1, 2) or upper.shape != (d,) or not np.all(lower < upper):
        raise ValueError(f"grid: need a 1-D or 2-D box with lower < upper, got {box}")
    shape = (int(size),) * d if np.ndim(size) == 0 else tuple(int(s) for s in size)
    if len(shape) != d or min(shape) < 1:
        raise ValueError(f"grid: size {size} does not give a positive size per axis of {d}")
    widths = (upper - lower) / np.asarray(shape)
    axes = [lower[i] + widths[i] * (np.arange(shape[i]) + 0.5) for i in range(d)]
    mesh = np.meshgrid(*axes, indexing="ij")
    return np.stack([m.ravel() for m in mesh], axis=1), widths, shape


def grid_points(box, size: int | Sequence[int]) -> tuple[Float[np.ndarray, "G d"], float]:
    """Cell centres of a regular grid over `box = (lower, upper)` (`d = 1` or `2` numbers
    each) with `size` cells per axis (an int, or one per axis), and the cell volume.

    Returns `points` `(G, d)`, `G = prod(size)`, in axis-0-major order (2-D: point
    `i * size[1] + j` is `(x0[i], x1[j])`, so rows `i * size[1] : (i + 1) * size[1]` are
    grid column `i`), and the volume `prod((upper - lower) / size)` (units of `theta`^d).
    """
    points, widths, _ = _grid(box, size)
    return points, float(np.prod(widths))


# ---- likelihood on the grid ----------------------------------------------------------------
def _solve_order(
    shape: tuple[int, ...], width: int | None, active: np.ndarray | None = None
) -> np.ndarray:
    """`(C, W)` flat grid indices of each batched solve (`G` marks padding); row `c + 1`'s
    member `j` is the grid neighbour of row `c`'s member `j`. `active` `(G,)`: the cells
    to solve (2-D: each column's active cells packed; columns without any are left out)."""
    n = math.prod(shape)
    if len(shape) == 2:
        order = np.arange(n).reshape(shape)
        if active is None:
            return order
        mask = np.asarray(active, bool).reshape(shape)
        cols = [order[i][mask[i]] for i in range(shape[0]) if mask[i].any()]
        if not cols:
            return np.zeros((0, 1), int)
        wide = max(len(c) for c in cols)
        return np.stack([np.concatenate([c, np.full(wide - len(c), n)]) for c in cols])
    width = min(n, 32) if width is None else int(width)
    calls = -(-n // width)
    order = np.arange(width)[None, :] * calls + np.arange(calls)[:, None]
    order = np.where(order < n, order, n)
    if active is not None:
        order = np.where(np.append(np.asarray(active, bool), False)[order], order, n)
        order = order[(order < n).any(axis=1)]
    return order


@eqx.filter_jit
def _column(observation_model, noise, y, x0, known, theta, warm):
    """One batched solve of the grid points `theta` `(W, d)` from `warm` `(W, 1, S, n_z)`:
    the log-likelihoods `(W,)` (`-inf` where it failed), convergence `(W,)` and the next
    column's warm starts (a failed member passes its own warm start on)."""
    width = theta.shape[0]

    def rows(a):
        return jnp.broadcast_to(a, (width, *a.shape))

    batch = Batch(rows(y), rows(x0), rows(known), warm, jnp.ones((width,), bool))
    pred = observation_model.predict(batch, theta[:, None])
    y_hat, z = pred.observations[:, 0], pred.z
    ok = pred.converged[:, 0] & jnp.all(jnp.isfinite(y_hat), axis=1)
    r = jnp.where(ok[:, None], (y - y_hat) / noise, 0.0)
    ll = -0.5 * jnp.sum(r**2, axis=1)
    return jnp.where(ok, ll, -jnp.inf), ok, jnp.where(ok[:, None, None, None], z, warm)


def grid_log_likelihood(
    observation_model: GameObservationModel,
    noise: Float[Array, " k"],
    observation: Float[Array, " k"],
    initial_states: Float[Array, "S nx"],
    known: Float[Array, " P"],
    points: Float[Array, "G d"],
    shape: Sequence[int],
    *,
    width: int | None = None,
    active: Float[np.ndarray, " G"] | None = None,
) -> tuple[Float[np.ndarray, " G"], int]:
    """Log-likelihood of one window at every grid point, and how many solves failed.

    Args:
        observation_model: the game-informed prediction (scenario, solver, segments).
        noise: `(k,)` the likelihood's observation noise (the model's `noise_std`).
        observation, initial_states, known: the window (`(k,)`; `(S, nx)` its segments'
            true initial states, or `(nx,)` for one segment; `(P,)`).
        points, shape: the grid of `grid_points` (`(G, d)`, axis-0-major) and its size
            per axis (`(s,)` or `(s0, s1)`, `prod = G`).
        width: 1-D only, the batch width of every solve (default `min(G, 32)`); in 2-D
            it is the column length `s1` (or its largest count of active cells).
        active: `(G,)` booleans, the cells to solve (default all); the others get
            `-inf`. For a prior with negligible mass there (`reference_posteriors`).

    Returns:
        `(G,)` values `-0.5 sum(((y - y_hat) / noise)^2)` (`-inf` where the solve did not
        converge, predicted non-finite observations, or the cell is not active) and the
        count of failed solves.
    """
    shape = tuple(int(s) for s in shape)
    points = np.asarray(points, dtype=np.float64)
    if points.shape != (math.prod(shape), len(shape)):
        raise ValueError(f"grid_log_likelihood: points {points.shape} do not match {shape}")
    if active is not None and np.shape(active) != (len(points),):
        raise ValueError(f"grid_log_likelihood: active {np.shape(active)} for {len(points)} cells")
    dtype = jnp.result_type(float)
    order = _solve_order(shape, width, active)
    padded = np.concatenate([points, points[-1:]])  # padding repeats the last point
    y, x0, kn = (jnp.asarray(a, dtype) for a in (observation, initial_states, known))
    x0 = x0[None] if x0.ndim == 1 else x0
    scenario = observation_model.scenario
    n_z = observation_model.game.mcp_size(dtype, scenario.with_hidden(kn, padded[0]))
    warm = jnp.zeros((order.shape[1], 1, x0.shape[0], n_z), dtype)
    noise = jnp.asarray(noise, dtype)
    lls, oks = [], []
    for idx in order:  # no host sync inside the loop: the calls queue up on the device
        ll_c, ok_c, warm = _column(
            observation_model, noise, y, x0, kn, jnp.asarray(padded[idx]), warm
        )
        lls.append(ll_c)
        oks.append(ok_c)
    out = np.full(len(points), -np.inf)
    if not lls:
        return out, 0
    ll, ok = np.asarray(jnp.stack(lls)), np.asarray(jnp.stack(oks))
    flat, valid = order.ravel(), order.ravel() < len(points)
    out[flat[valid]] = ll.ravel()[valid]
    return out, int(np.sum(~ok.ravel()[valid]))


# ---- the prior -----------------------------------------------------------------------------
@eqx.filter_jit
def log_prior_density(mixture: GoalMixture, points: Float[Array, "G d"]) -> Float[Array, " G"]:
    """Log-density of the prior mixture at `points` `(G, d)` (per unit `theta`^d).

    This is the unclamped Gaussian mixture density, which is the prior's density inside
    the box: `GoalMixture.sample` clamps to the box, which moves the mixture's mass
    outside the box onto its boundary as a point mass the grid leaves out. That mass
    (`clamped_mass`) is 4.3e-4 for the toy line, 1.0e-9 for the highway and 1.3e-3 for
    the intersection (0.13%: each component's narrow axis is 3 std from the box edge).
    """
    x = jnp.asarray(points)[:, None, :]
    mean, std = jnp.asarray(mixture.means), jnp.asarray(mixture.stds)
    log_c = -0.5 * jnp.sum(((x - mean) / std) ** 2 + jnp.log(2 * jnp.pi * std**2), axis=-1)
    return jax.nn.logsumexp(log_c + jnp.log(jnp.asarray(mixture.weights)), axis=1)


def clamped_mass(mixture: GoalMixture) -> float:
    """Probability that an unclamped mixture draw falls outside the box (the point mass
    clamping puts on the boundary): `1 - sum_c w_c prod_i P(lo_i <= X_ci <= hi_i)`."""
    inside = 0.0
    for w, mean, std in zip(mixture.weights, mixture.means, mixture.stds, strict=True):
        p = w
        for m, s, lo, hi in zip(mean, std, *mixture.box, strict=True):
            p *= 0.5 * (math.erf((hi - m) / (s * math.sqrt(2))) - math.erf((lo - m) / (s * 2**0.5)))
        inside += p
    return 1.0 - inside


# ---- one posterior -------------------------------------------------------------------------
class GridPosterior(eqx.Module):
    """A posterior on a grid: constant density on each cell, cell masses `exp(log_weights)`.

    Attributes:
        points: `(G, d)` cell centres (axis-0-major, see `grid_points`).
        widths: `(d,)` cell widths (units of `theta`).
        log_weights: `(G,)` log posterior mass of each cell (logsumexp 0).
        log_likelihood: `(G,)` the raw log-likelihood (`-inf` at failed solves).
        failed: number of grid solves that did not converge.
        shape: cells per axis.
    """

    points: Float[Array, "G d"]
    widths: Float[Array, " d"]
    log_weights: Float[Array, " G"]
    log_likelihood: Float[Array, " G"]
    failed: Int[Array, ""]
    shape: tuple[int, ...] = eqx.field(static=True)

    @classmethod
    def from_log_likelihood(cls, points, widths, shape, log_likelihood, log_prior, failed=0):
        """Normalise `log_likelihood + log_prior` (both `(G,)`) over the cells (equal
        volumes, so cell masses are proportional to the densities at the centres)."""
        log_likelihood = np.asarray(log_likelihood, dtype=np.float64)
        logp = log_likelihood + np.asarray(log_prior, dtype=np.float64)
        top = np.max(logp)
        if not np.isfinite(top):
            raise ValueError("GridPosterior: no cell has positive posterior mass")
        logp = logp - (top + np.log(np.sum(np.exp(logp - top))))
        return cls(
            jnp.asarray(points),
            jnp.asarray(widths),
            jnp.asarray(logp),
            jnp.asarray(log_likelihood),
            jnp.asarray(int(failed)),
            tuple(int(s) for s in shape),
        )

    @property
    def cell_volume(self) -> Float[Array, ""]:
        return jnp.prod(self.widths)

    @property
    def probabilities(self) -> Float[Array, " G"]:
        """Cell masses `(G,)` (sum 1)."""
        return jnp.exp(self.log_weights)

    @property
    def lower(self) -> Float[Array, " d"]:
        return self.points[0] - 0.5 * self.widths

    @property
    def upper(self) -> Float[Array, " d"]:
        return self.points[-1] + 0.5 * self.widths

    @eqx.filter_jit
    def sample(self, n: int, *, key: PRNGKeyArray) -> Float[Array, "n d"]:
        """`n` draws: a cell by its mass, then a uniform point inside it."""
        k1, k2 = jax.random.split(key)
        cell = jax.random.categorical(k1, self.log_weights, shape=(n,))
        u = jax.random.uniform(k2, (n, self.points.shape[1]), dtype=self.points.dtype) - 0.5
        return self.points[cell] + u * self.widths

    @eqx.filter_jit
    def mass(self, mask: Bool[Array, " G"]) -> Float[Array, ""]:
        """Posterior mass of the cells where `mask` `(G,)` holds."""
        return jnp.sum(jnp.where(jnp.asarray(mask), self.probabilities, 0.0))

    @eqx.filter_jit
    def mean(self) -> Float[Array, " d"]:
        """Mean `(d,)` (the same for the cell-wise constant density and the midpoint rule)."""
        return self.probabilities @ self.points

    @eqx.filter_jit
    def covariance(self, *, within_cell: bool = True) -> Float[Array, "d d"]:
        """Covariance `(d, d)`. With `within_cell`, of the cell-wise constant density (what
        `sample` draws from): the midpoint-rule value plus `diag(widths^2 / 12)`
        (Sheppard's correction). Without, the midpoint rule alone, the better estimate
        of a smooth posterior's covariance (its error is exponentially small in
        `(posterior std / width)^2` for a Gaussian inside the box)."""
        c = self.points - self.mean()
        cov = (self.probabilities[:, None] * c).T @ c
        return cov + jnp.diag(self.widths**2 / 12.0) if within_cell else cov

    @eqx.filter_jit
    def cell_index(self, x: Float[Array, "n d"]) -> Int[Array, " n"]:
        """Flat index `(n,)` of the cell holding each point, `-1` outside the (closed) box."""
        x = jnp.atleast_2d(jnp.asarray(x))
        inside = jnp.all((x >= self.lower) & (x <= self.upper), axis=1)
        ij = jnp.floor((x - self.lower) / self.widths).astype(int)
        ij = jnp.clip(ij, 0, jnp.asarray(self.shape) - 1)  # the upper faces belong inside
        flat = ij[:, 0] if len(self.shape) == 1 else ij[:, 0] * self.shape[1] + ij[:, 1]
        return jnp.where(inside, flat, -1)

    @eqx.filter_jit
    def log_density(self, x: Float[Array, "n d"]) -> Float[Array, " n"]:
        """Log posterior density `(n,)` at `x` (per unit `theta`^d; `-inf` outside)."""
        idx = self.cell_index(x)
        logp = self.log_weights[jnp.maximum(idx, 0)] - jnp.log(self.cell_volume)
        return jnp.where(idx >= 0, logp, -jnp.inf)

    @eqx.filter_jit
    def marginal(self, axis: int) -> tuple[Float[Array, " s"], Float[Array, " s"]]:
        """Cell centres `(s,)` along `axis` and the marginal cell masses `(s,)`."""
        other = tuple(i for i in range(len(self.shape)) if i != axis)
        centres = self.lower[axis] + self.widths[axis] * (jnp.arange(self.shape[axis]) + 0.5)
        return centres, self.probabilities.reshape(self.shape).sum(axis=other)
