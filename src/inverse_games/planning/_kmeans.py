"""k-means clustering of posterior samples into planning hypotheses (B-PinE).

Why our own: the planner clusters 1000 samples at every simulation step, inside the
real-time loop, so it must be jittable and fast for tiny problems (k = 2, d = 2), and
deterministic for a given key. scikit-learn's `KMeans` is neither jittable nor a
dependency of this package; this is Lloyd's algorithm with k-means++ seeding and a few
restarts, checked in the tests against `scipy.cluster.vq.kmeans2` and against the
optimal partition of well-separated data.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, Int, PRNGKeyArray


class Clusters(eqx.Module):
    """k-means result, clusters sorted by weight (heaviest first).

    Attributes:
        centres: `(k, d)` cluster means.
        weights: `(k,)` share of the points in each cluster (sum 1).
        labels: `(n,)` cluster of each point (index into `centres`).
        inertia: sum of squared distances of the points to their centres.
    """

    centres: Float[Array, "k d"]
    weights: Float[Array, " k"]
    labels: Int[Array, " n"]
    inertia: Float[Array, ""]


def _plus_plus(points, k, key):
    """k-means++ seeding: each next centre drawn with probability proportional to the
    squared distance to the nearest centre chosen so far."""
    n = points.shape[0]
    k0, key = jax.random.split(key)
    first = points[jax.random.randint(k0, (), 0, n)]
    centres = jnp.zeros((k, points.shape[1]), points.dtype).at[0].set(first)
    d2 = jnp.sum((points - first) ** 2, axis=1)

    def body(i, carry):
        centres, d2, key = carry
        key, sub = jax.random.split(key)
        p = d2 / jnp.maximum(jnp.sum(d2), jnp.finfo(d2.dtype).tiny)
        # All points coincident: p is zero everywhere, fall back to uniform.
        p = jnp.where(jnp.sum(d2) > 0, p, jnp.full_like(p, 1.0 / n))
        c = points[jax.random.choice(sub, n, p=p)]
        centres = centres.at[i].set(c)
        d2 = jnp.minimum(d2, jnp.sum((points - c) ** 2, axis=1))
        return centres, d2, key

    centres, _, _ = jax.lax.fori_loop(1, k, body, (centres, d2, key))
    return centres


def _assign(points, sq, centres):
    """Labels `(n,)` and squared distances `(n,)` to the nearest centre. Why this form:
    `argmin_k |p - c_k|^2 = argmin_k (|c_k|^2 - 2 p . c_k)` is one `(n, d) x (d, k)`
    product, a third of the work of forming every difference `p - c_k`."""
    scores = jnp.sum(centres**2, axis=-1) - 2.0 * points @ centres.T  # (n, k)
    labels = jnp.argmin(scores, axis=1)
    return labels, jnp.maximum(sq + jnp.min(scores, axis=1), 0.0)


def _lloyd(points, centres, iterations):
    """Lloyd's iteration from `centres` until no label changes (then the centres are a
    fixed point) or `iterations` updates."""
    sq = jnp.sum(points**2, axis=1)
    k = centres.shape[0]

    def update(centres, labels):
        one_hot = jax.nn.one_hot(labels, k, dtype=points.dtype)
        counts = one_hot.sum(axis=0)
        sums = one_hot.T @ points
        # An empty cluster keeps its centre.
        return jnp.where(counts[:, None] > 0, sums / jnp.maximum(counts, 1)[:, None], centres)

    def cond(carry):
        i, _, _, changed = carry
        return (i < iterations) & changed

    def body(carry):
        i, centres, labels, _ = carry
        centres = update(centres, labels)
        new, _ = _assign(points, sq, centres)
        return i + 1, centres, new, jnp.any(new != labels)

    labels, _ = _assign(points, sq, centres)
    _, centres, labels, _ = jax.lax.while_loop(
        cond, body, (jnp.asarray(0), centres, labels, jnp.asarray(True))
    )
    _, d2 = _assign(points, sq, centres)
    return centres, labels, jnp.sum(d2)


def kmeans(
    points: Float[Array, "n d"],
    k: int,
    *,
    key: PRNGKeyArray,
    iterations: int = 30,
    restarts: int = 4,
    initial: Float[Array, "k d"] | None = None,
) -> Clusters:
    """Cluster `points` `(n, d)` into `k` groups: Lloyd's algorithm (at most `iterations`
    updates, stopping early once no label changes) from each of `restarts` k-means++
    seedings and, if given, from the centres `initial` `(k, d)` (a warm start: the
    previous step's clusters); the run of least inertia is kept.
    Jittable (`k`, `iterations`, `restarts` static); clusters come sorted by weight,
    heaviest first, ties broken by index."""
    points = jnp.asarray(points)
    if points.ndim != 2 or points.shape[0] < k or k < 1:
        raise ValueError(f"kmeans: need (n, d) points with n >= k >= 1, got {points.shape}, k={k}")
    if restarts < 0 or (restarts == 0 and initial is None):
        raise ValueError(f"kmeans: need restarts >= 1 (or initial centres), got {restarts}")
    seeds = []
    if restarts > 0:
        keys = jax.random.split(key, restarts)
        seeds.append(jax.vmap(lambda kk: _plus_plus(points, k, kk))(keys))
    if initial is not None:
        initial = jnp.asarray(initial, points.dtype)
        if initial.shape != (k, points.shape[1]):
            raise ValueError(
                f"kmeans: initial centres have shape {initial.shape}, expected "
                f"({k}, {points.shape[1]})"
            )
        seeds.append(initial[None])
    centres, labels, inertia = jax.vmap(lambda c: _lloyd(points, c, iterations))(
        jnp.concatenate(seeds)
    )
    best = jnp.argmin(inertia)
    centres, labels, inertia = centres[best], labels[best], inertia[best]
    weights = jnp.bincount(labels, length=k).astype(points.dtype) / points.shape[0]
    order = jnp.argsort(-weights, stable=True)
    rank = jnp.argsort(order)
    return Clusters(centres[order], weights[order], rank[labels], inertia)


def medoids(
    points: Float[Array, "n d"],
    labels: Int[Array, " n"],
    centres: Float[Array, "k d"],
    candidates: int = 256,
) -> Float[Array, "k d"]:
    """Each cluster's medoid: the point of the cluster with the smallest sum of Euclidean
    distances to the cluster's points, searched among the first `candidates` points (the
    samples are in random order, so that is a random subset; all of them if `n` is
    smaller). A cluster's mean can fall between two modes of the distribution, where no
    point is; its medoid is one of its points. A cluster with no candidate keeps its
    centre from `centres` `(k, d)`. Cost `candidates x n` distances."""
    n, k = points.shape[0], centres.shape[0]
    m = min(candidates, n)
    cand, cand_labels = points[:m], labels[:m]
    dist = jnp.sqrt(jnp.sum((cand[:, None, :] - points[None, :, :]) ** 2, axis=-1))  # (m, n)
    same = cand_labels[:, None] == labels[None, :]
    cost = jnp.sum(jnp.where(same, dist, 0.0), axis=1)  # (m,)

    def one(c):
        mine = cand_labels == c
        best = jnp.argmin(jnp.where(mine, cost, jnp.inf))
        return jnp.where(jnp.any(mine), cand[best], centres[c])

    return jax.vmap(one)(jnp.arange(k))
