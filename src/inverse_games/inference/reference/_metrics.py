"""Posterior-quality metrics on samples of the hidden parameters.

A learned posterior (`StructuredVAE.sample_posterior`) or prior (`sample_prior`) is
compared with the exact references, which are either samples (`GridPosterior.sample`,
`GoalMixture.sample`) or a `GridPosterior` itself, by

* `energy_distance`: a metric between distributions that needs only samples (no density
  of the learned model exists in closed form), zero iff the distributions are equal;
* `mode_mass`: the probability of one mode of the true prior (e.g. "left turn"), which
  is what a multimodal belief must get right for planning;
* `mixture_modes`: weights, means and spreads of the samples per mode of the true prior,
  to compare a learned prior with the mixture it should have recovered.

Samples are `(n, d)` arrays in the scenario's units; results are numpy values.
"""

from __future__ import annotations

from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ...scenarios import GoalMixture
from ._grid import GridPosterior


def _as_samples(x, name: str) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64)
    x = x[:, None] if x.ndim == 1 else x
    if x.ndim != 2 or len(x) < 2:
        raise ValueError(f"{name}: need samples of shape (n, d) with n >= 2, got {x.shape}")
    return x


def _distance_sum(a: np.ndarray, b: np.ndarray, block: int) -> float:
    """`sum_ij |a_i - b_j|` by blocks of `block` rows (memory `block * len(b) * d`)."""
    total = 0.0
    for i in range(0, len(a), block):
        diff = a[i : i + block, None, :] - b[None, :, :]
        total += float(np.sum(np.sqrt(np.sum(diff**2, axis=-1))))
    return total


def energy_distance(
    x: Float[Array, "n d"], y: Float[Array, "m d"], *, unbiased: bool = False, block: int = 512
) -> float:
    """Energy distance `2 E|X - Y| - E|X - X'| - E|Y - Y'|` (Euclidean norm) between the
    distributions of the samples `x` `(n, d)` and `y` `(m, d)` (`(n,)` for `d = 1`).

    By default the V-statistic: every pair, including `i = j` (zero distances), so it is
    the energy distance between the two empirical distributions, never negative, but
    biased upwards by about `(E|X - X'|) / n + (E|Y - Y'|) / m`. With `unbiased`, the
    U-statistic (the within-sample means over `i != j`): unbiased, can be slightly
    negative. Computed by blocks of `block` rows (a few MB for `n = m = 2000`, `d = 2`).
    Units of `theta`.
    """
    x, y = _as_samples(x, "energy_distance"), _as_samples(y, "energy_distance")
    if x.shape[1] != y.shape[1]:
        raise ValueError(f"energy_distance: samples of dimensions {x.shape[1]} and {y.shape[1]}")
    n, m = len(x), len(y)
    xy = _distance_sum(x, y, block) / (n * m)
    xx = _distance_sum(x, x, block) / (n * (n - 1) if unbiased else n * n)
    yy = _distance_sum(y, y, block) / (m * (m - 1) if unbiased else m * m)
    return 2.0 * xy - xx - yy


def components(mixture: GoalMixture, points: Float[Array, "n d"]) -> np.ndarray:
    """`(n,)` index of each point's most likely mixture component (`mixture.component`)."""
    points = np.asarray(points, dtype=np.float64)
    points = points[:, None] if points.ndim == 1 else points
    return np.asarray(_components(mixture, jnp.asarray(points, jnp.result_type(float))))


@eqx.filter_jit
def _components(mixture, points):
    return jax.vmap(mixture.component)(points)


def _component_index(mixture: GoalMixture, component: int | str) -> int:
    if isinstance(component, str):
        if component not in mixture.names:
            raise ValueError(f"mode_mass: no component {component!r} (have {mixture.names})")
        return mixture.names.index(component)
    if not 0 <= int(component) < len(mixture.weights):
        raise ValueError(f"mode_mass: component {component} of {len(mixture.weights)}")
    return int(component)


def mode_mass(
    samples: Float[Array, "n d"] | GridPosterior, mixture: GoalMixture, component: int | str
) -> float:
    """Probability of one mode of `mixture` (an index, or a name of `mixture.names`):
    the fraction of `samples` `(n, d)` whose most likely component it is, or for a
    `GridPosterior` the posterior mass of the cells whose centre's it is."""
    c = _component_index(mixture, component)
    if isinstance(samples, GridPosterior):
        return float(samples.mass(jnp.asarray(components(mixture, samples.points) == c)))
    return float(np.mean(components(mixture, _as_samples(samples, "mode_mass")) == c))


class MixtureModes(NamedTuple):
    """Samples grouped by the component of the true mixture they are most likely under.

    Attributes:
        weights: `(C,)` fraction of the samples in each component.
        means, stds: `(C, d)` their mean and standard deviation per axis (NaN for a
            component with no sample, standard deviation NaN with fewer than two).
    """

    weights: np.ndarray
    means: np.ndarray
    stds: np.ndarray


def mixture_modes(samples: Float[Array, "n d"], mixture: GoalMixture) -> MixtureModes:
    """Weights, means and standard deviations of `samples` `(n, d)` per component of
    `mixture` (assigned by `mixture.component`): for comparing a learned prior's samples
    with the true mixture's `weights`, `means` and `stds`. Only meaningful for a mixture
    whose components barely overlap (each one's own spread is cut at the boundaries)."""
    x = _as_samples(samples, "mixture_modes")
    label = components(mixture, x)
    n_c, d = len(mixture.weights), x.shape[1]
    weights = np.array([np.mean(label == c) for c in range(n_c)])
    means, stds = np.full((n_c, d), np.nan), np.full((n_c, d), np.nan)
    for c in range(n_c):
        part = x[label == c]
        if len(part):
            means[c] = part.mean(axis=0)
        if len(part) > 1:
            stds[c] = part.std(axis=0, ddof=1)
    return MixtureModes(weights, means, stds)


def mode_mean_errors(samples: Float[Array, "n d"], mixture: GoalMixture) -> np.ndarray:
    """`(C,)` distance of each mode's sample mean from the true component's mean, in units
    of that component's standard deviations (`sqrt(sum_i ((m_i - mu_i) / sigma_i)^2)`):
    `<= 1` means the learned mode sits within one standard deviation of the true one.
    NaN for a mode with no sample."""
    modes = mixture_modes(samples, mixture)
    mean, std = np.asarray(mixture.means), np.asarray(mixture.stds)
    return np.sqrt(np.sum(((modes.means - mean) / std) ** 2, axis=1))


class PriorReport(NamedTuple):
    """A learned prior against the true one (`prior_report`).

    Attributes:
        energy_distance: between the learned and the true prior's samples.
        mode_weights: `(C,)` the learned prior's mass per true component.
        mode_means: `(C, d)` its mean per component.
        mode_mean_error_std: `(C,)` `mode_mean_errors`.
        mode_stds: `(C, d)` its standard deviation per component and axis.
    """

    energy_distance: float
    mode_weights: np.ndarray
    mode_means: np.ndarray
    mode_mean_error_std: np.ndarray
    mode_stds: np.ndarray


def prior_report(
    learned: Float[Array, "n d"], true: Float[Array, "m d"], mixture: GoalMixture
) -> PriorReport:
    """How close a learned prior's samples `learned` `(n, d)` are to the true prior
    `mixture`, whose own samples are `true` `(m, d)`: by energy distance (where the shape
    of each mode counts) and per mode by weight, location and spread. Likelihood-free:
    nothing here depends on the model's likelihood."""
    modes = mixture_modes(learned, mixture)
    return PriorReport(
        energy_distance=energy_distance(learned, true),
        mode_weights=modes.weights,
        mode_means=modes.means,
        mode_mean_error_std=mode_mean_errors(learned, mixture),
        mode_stds=modes.stds,
    )


def mean_rmse(
    means: Float[Array, "N d"], truth: Float[Array, "N d"], mask: np.ndarray | None = None
) -> float:
    """Root mean squared Euclidean distance between posterior means `(N, d)` and the true
    hidden parameters `(N, d)`, over the rows where `mask` holds (all by default)."""
    means, truth = np.asarray(means, np.float64), np.asarray(truth, np.float64)
    if means.shape != truth.shape or means.ndim != 2:
        raise ValueError(f"mean_rmse: means {means.shape} and truth {truth.shape} must be (N, d)")
    mask = np.ones(len(means), bool) if mask is None else np.asarray(mask, bool)
    if mask.shape != (len(means),):
        raise ValueError(f"mean_rmse: mask {mask.shape} for {len(means)} rows")
    if not mask.any():
        return float("nan")
    return float(np.sqrt(np.mean(np.sum((means[mask] - truth[mask]) ** 2, axis=1))))
