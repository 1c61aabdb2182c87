"""k-means against the optimal partition of separated data and against scipy."""

import jax
import jax.numpy as jnp
import numpy as np
from scipy.cluster.vq import kmeans2

from inverse_games.planning import kmeans


def test_recovers_two_well_separated_clusters():
    rng = np.random.default_rng(0)
    a = rng.normal([0.45, -0.15], 0.02, size=(700, 2))
    b = rng.normal([-0.15, -0.45], 0.02, size=(300, 2))
    points = jnp.asarray(np.concatenate([a, b]))
    out = jax.jit(lambda p, k: kmeans(p, 2, key=k))(points, jax.random.PRNGKey(1))
    # Heaviest first; the partition is the true one, so centres are the sample means.
    assert np.allclose(out.weights, [0.7, 0.3])
    assert np.allclose(out.centres[0], a.mean(0)) and np.allclose(out.centres[1], b.mean(0))
    assert np.array_equal(np.asarray(out.labels), np.r_[np.zeros(700), np.ones(300)])
    expected = np.sum((a - a.mean(0)) ** 2) + np.sum((b - b.mean(0)) ** 2)
    assert np.isclose(float(out.inertia), expected)


def test_inertia_matches_scipy_on_overlapping_data():
    """Overlapping data has local optima: ours (4 seedings) is within 1% of scipy's best
    of 4 seedings, and is a fixed point of Lloyd's iteration (each centre the mean of its
    points)."""
    rng = np.random.default_rng(2)
    for trial in range(5):
        points = rng.normal(size=(400, 2)) * [1.0, 0.3] + rng.normal(size=2)
        ours = kmeans(jnp.asarray(points), 3, key=jax.random.PRNGKey(trial))
        best_scipy = np.inf
        for seed in range(4):
            centres, labels = kmeans2(points, 3, minit="++", seed=seed, iter=30)
            best_scipy = min(best_scipy, np.sum((points - centres[labels]) ** 2))
        assert float(ours.inertia) <= best_scipy * 1.01
        labels = np.asarray(ours.labels)
        for c in range(3):
            assert np.allclose(ours.centres[c], points[labels == c].mean(0), atol=1e-6)
        assert np.isclose(float(ours.weights.sum()), 1.0)
        assert np.all(np.diff(np.asarray(ours.weights)) <= 0)


def test_degenerate_inputs():
    same = jnp.ones((10, 2))
    out = kmeans(same, 2, key=jax.random.PRNGKey(0))
    assert np.allclose(out.centres, 1.0) and np.isfinite(float(out.inertia))
    import pytest

    with pytest.raises(ValueError, match="n >= k"):
        kmeans(jnp.ones((1, 2)), 2, key=jax.random.PRNGKey(0))


def test_warm_start_from_the_optimum_stays_there_and_bad_shapes_are_named():
    """The previous step's centres as the only seeding (`restarts=0`): from the optimal
    partition's means Lloyd's iteration is at its fixed point at once; from the blobs
    swapped and slightly off it finds the same partition."""
    rng = np.random.default_rng(3)
    a = rng.normal([0.45, -0.15], 0.02, size=(600, 2))
    b = rng.normal([-0.15, -0.45], 0.02, size=(400, 2))
    points = jnp.asarray(np.concatenate([a, b]))
    means = np.stack([a.mean(0), b.mean(0)])
    for initial in (means, means[::-1] + 0.05):
        out = kmeans(points, 2, key=jax.random.PRNGKey(0), restarts=0, initial=initial)
        np.testing.assert_allclose(out.centres, means, atol=1e-12)
        np.testing.assert_allclose(out.weights, [0.6, 0.4])
    import pytest

    with pytest.raises(ValueError, match=r"initial centres have shape \(3, 2\)"):
        kmeans(points, 2, key=jax.random.PRNGKey(0), initial=np.zeros((3, 2)))
    with pytest.raises(ValueError, match="restarts >= 1"):
        kmeans(points, 2, key=jax.random.PRNGKey(0), restarts=0)


def test_medoids_are_the_brute_force_medoids_and_lie_on_the_data():
    from inverse_games.planning import medoids

    rng = np.random.default_rng(2)
    # Cluster 0 holds two tight blobs: its mean falls between them, where no point is.
    a = rng.normal([0.0, 0.0], 0.02, (60, 2))
    b = rng.normal([1.0, 0.0], 0.02, (40, 2))
    c = rng.normal([0.0, 3.0], 0.05, (50, 2))
    points = np.concatenate([a, b, c])
    labels = np.array([0] * 100 + [1] * 50)
    perm = rng.permutation(len(points))
    points, labels = points[perm], labels[perm]
    means = np.stack([points[labels == k].mean(0) for k in (0, 1)])
    got = np.asarray(medoids(jnp.asarray(points), jnp.asarray(labels), jnp.asarray(means), 150))
    for k in (0, 1):
        part = points[labels == k]
        cost = np.linalg.norm(part[:, None] - part[None], axis=-1).sum(1)
        assert np.allclose(got[k], part[np.argmin(cost)])
    # The heavier blob's medoid, not the empty middle the mean sits in.
    assert np.linalg.norm(got[0] - [0.0, 0.0]) < 0.1 and abs(means[0, 0] - 0.4) < 0.05
    # A cluster without a candidate keeps its given centre.
    few = np.asarray(medoids(jnp.asarray(points), jnp.asarray(labels), jnp.asarray(means), 1))
    assert np.allclose(few[1 - labels[0]], means[1 - labels[0]])
