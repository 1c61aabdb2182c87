"""Belief clusters shared by the belief planners: the posterior (or prior) samples of every
episode given its last observation window (and the ego's camera features, when it has
one), clustered by k-means into `K` hypotheses and aligned with the previous step's.

Common random numbers: each episode draws its posterior samples and k-means seeds with
the same key at every step (see `_belief.py`).
"""

from __future__ import annotations

import itertools
from typing import Literal, Protocol

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, PRNGKeyArray

from .._devices import check_devices
from ..solver import SemismoothNewton
from ._kmeans import kmeans, medoids
from ._solver import PLAN_SOLVER


class BeliefModel(Protocol):
    def sample_posterior(self, observation: Array, n: int, *, key: PRNGKeyArray) -> Array: ...

    def sample_prior(self, n: int, *, key: PRNGKeyArray) -> Array: ...


class BeliefSettings(eqx.Module):
    """Shared settings of the belief planners.

    Attributes:
        samples: posterior samples per step (1000 in the paper).
        hypotheses: k-means clusters `K` (2 in the paper).
        kmeans_iterations: at most this many Lloyd updates per seeding (it stops
            earlier once no label changes).
        kmeans_restarts: k-means++ seedings per step. The previous step's hypotheses
            are one more seeding (a warm start: the belief moves little from step to
            step), so two suffice; the best of the runs is kept.
        sampling_dtype: `"float32"` (default) draws and clusters the samples in single
            precision, whatever the model's; `"model"` in the model's own. Why: the
            samples only make cluster means (their sampling noise is about 1e-2 of the
            goal box), and single precision halves the per-step cost of decoding 1000
            samples and clustering them, the larger part of a belief planner's step.
        representative: a hypothesis's goal: `"mean"` (default, the paper's) of its
            cluster, or `"medoid"` (`planning.medoids`), a sample of the cluster, which
            lies on the distribution where a mean can fall between its modes.
        solver: options of the game solves (`PLAN_SOLVER`).
        devices: the episodes' game solves of every step are split over these devices
            (`solve_games`; for example `tuple(jax.devices())`); `None` (default), one.
            Only a batch of several episodes gains (a study, a fleet of vehicles).
    """

    samples: int = eqx.field(default=1000, static=True)
    hypotheses: int = eqx.field(default=2, static=True)
    kmeans_iterations: int = eqx.field(default=30, static=True)
    kmeans_restarts: int = eqx.field(default=2, static=True)
    sampling_dtype: Literal["float32", "model"] = eqx.field(default="float32", static=True)
    representative: Literal["mean", "medoid"] = eqx.field(default="mean", static=True)
    solver: SemismoothNewton = PLAN_SOLVER
    devices: tuple | None = eqx.field(default=None, static=True)

    def __check_init__(self):
        if self.devices is not None and not isinstance(self.devices, tuple):
            raise TypeError(
                "belief planner: devices must be None or a tuple of jax.Device, for "
                f"example tuple(jax.devices()); got {self.devices!r}"
            )
        check_devices(self.devices, "belief planner")
        if self.hypotheses < 1:
            raise ValueError(f"belief planner: hypotheses must be >= 1, got {self.hypotheses}")
        if self.samples < self.hypotheses:
            raise ValueError(
                f"belief planner: samples ({self.samples}) must be >= hypotheses "
                f"({self.hypotheses})"
            )
        if self.kmeans_iterations < 1 or self.kmeans_restarts < 1:
            raise ValueError("belief planner: kmeans_iterations and kmeans_restarts must be >= 1")
        if self.sampling_dtype not in ("float32", "model"):
            raise ValueError(
                "belief planner: sampling_dtype must be 'float32' or 'model', got "
                f"{self.sampling_dtype!r}"
            )
        if self.representative not in ("mean", "medoid"):
            raise ValueError(
                "belief planner: representative must be 'mean' or 'medoid', got "
                f"{self.representative!r}"
            )


def _observation(scenario, history, dtype):
    """`(E, k)` flattened observation of the last window, and whether it exists."""
    _, seen = history.window(scenario.horizon)
    obs = jax.vmap(scenario.observe)(seen).reshape(seen.shape[0], -1)
    return obs.astype(dtype), history.has_window(scenario.horizon)


@eqx.filter_jit
def _cluster(model, settings: BeliefSettings, scenario, history, previous, keys, features=None):
    """Posterior (or, before the first window, prior) samples of every episode clustered
    into `K` hypotheses `(E, K, d)` with weights `(E, K)`, aligned with `previous`
    hypotheses (the permutation closest to them) so that warm starts stay with their
    branch. With `features` `(E, F)` (a camera, `_perception.py`), the samples are the
    posterior given the window and the frame, and before the first window given the
    frame alone."""
    if settings.sampling_dtype == "float32":
        model = jax.tree_util.tree_map(
            lambda a: a.astype(jnp.float32) if eqx.is_inexact_array(a) else a, model
        )
    sample_dtype = model_dtype(model)
    obs, has = _observation(scenario, history, sample_dtype)

    if features is not None:
        features = features.astype(sample_dtype)

        def posterior(y, f, key):
            k = jax.random.split(key)[0]
            return model.sample_posterior(y, settings.samples, key=k, features=f)

        def prior(y, f, key):
            del y
            k = jax.random.split(key)[1]
            return model.sample_posterior(None, settings.samples, key=k, features=f)

        return cluster(
            settings,
            jax.lax.cond(has, jax.vmap(posterior), jax.vmap(prior), obs, features, keys),
            previous,
            keys,
        )

    def posterior(y, key):
        return model.sample_posterior(y, settings.samples, key=jax.random.split(key)[0])

    def prior(y, key):
        del y
        return model.sample_prior(settings.samples, key=jax.random.split(key)[1])

    # One branch runs (the step is the same for every episode): decoding both the
    # posterior and the prior samples would double the sampling cost.
    samples = jax.lax.cond(has, jax.vmap(posterior), jax.vmap(prior), obs, keys)
    return cluster(settings, samples, previous, keys)


def cluster(settings: BeliefSettings, samples, previous, keys):
    """Each episode's samples `(E, n, d)` clustered by k-means into `K` hypotheses
    `(E, K, d)` (cluster means, or medoids) with their shares `(E, K)` as weights,
    aligned with the `previous` hypotheses `(E, K, d)` (the permutation closest to
    them); the episodes' `keys` seed k-means."""
    dtype = previous.dtype

    def one(points, key, warm):
        k = jax.random.split(key, 3)
        c = kmeans(
            points,
            settings.hypotheses,
            key=k[2],
            iterations=settings.kmeans_iterations,
            restarts=settings.kmeans_restarts,
            initial=warm.astype(points.dtype),
        )
        # Shares counted in the planner's precision (exact fractions of the samples).
        weights = jnp.bincount(c.labels, length=settings.hypotheses).astype(dtype)
        centres = c.centres
        if settings.representative == "medoid":
            centres = medoids(points, c.labels, centres)
        return centres.astype(dtype), weights / points.shape[0]

    centres, weights = jax.vmap(one)(samples, keys, previous)
    return _align(centres, weights, previous)


def model_dtype(model) -> jnp.dtype:
    leaves = [x for x in jax.tree_util.tree_leaves(model) if eqx.is_inexact_array(x)]
    return leaves[0].dtype if leaves else jnp.result_type(float)


def _align(centres, weights, previous):
    """Reorder each episode's clusters by the permutation nearest to `previous`."""
    k = centres.shape[1]
    perms = jnp.asarray(list(itertools.permutations(range(k))))  # (k!, k)

    def one(c, w, p):
        cost = jax.vmap(lambda perm: jnp.sum((c[perm] - p) ** 2))(perms)
        perm = perms[jnp.argmin(cost)]
        return c[perm], w[perm]

    return jax.vmap(one)(centres, weights, previous)
