"""Extreme deconvolution (`deconvolve`) against closed forms and a known mixture."""

import numpy as np
import pytest

from inverse_games.inference import deconvolve


def test_one_gaussian_with_common_noise_is_the_sample_moments_less_the_noise():
    # One diagonal Gaussian seen through a common diagonal noise S: the maximum-likelihood
    # fit of N(m, V + S) is the sample mean and, per axis, the sample variance less S.
    rng = np.random.default_rng(0)
    noise = np.array([0.3, 0.05])
    w = rng.normal([1.0, -2.0], [0.5, 0.2], (4000, 2)) + rng.normal(0, noise, (4000, 2))
    cov = np.broadcast_to(np.diag(noise**2), (4000, 2, 2))
    fit = deconvolve(w, cov, 1)
    weights, means, stds = fit.weights, fit.means, fit.stds
    assert fit.converged and fit.iterations < 500
    np.testing.assert_allclose(weights, [1.0])
    np.testing.assert_allclose(means[0], w.mean(0), atol=1e-6)
    np.testing.assert_allclose(stds[0] ** 2, w.var(0) - noise**2, rtol=1e-4)


def test_a_mixture_seen_through_unequal_noise_is_recovered_not_widened():
    # Two narrow modes; a third of the points are seen with an error 10 times the modes'
    # width along one axis. Deconvolved, the mixture is the true one; the points' own
    # spread along that axis is several times wider.
    rng = np.random.default_rng(3)
    n = 3000
    c = rng.random(n) < 0.3
    true_means = np.array([[0.45, -0.15], [-0.15, -0.45]])
    true_stds = np.array([[0.02, 0.03], [0.03, 0.02]])
    theta = np.where(
        c[:, None],
        rng.normal(true_means[0], true_stds[0], (n, 2)),
        rng.normal(true_means[1], true_stds[1], (n, 2)),
    )
    sd = np.where(rng.random((n, 1)) < 1 / 3, [0.005, 0.2], [0.005, 0.005])
    w = theta + rng.normal(0, sd)
    cov = np.einsum("ni,ij->nij", sd**2, np.eye(2))
    fit = deconvolve(w, cov, 2)
    weights, means, stds = fit.weights, fit.means, fit.stds
    np.testing.assert_allclose(weights, [0.3, 0.7], atol=0.03)
    np.testing.assert_allclose(means, true_means, atol=0.01)
    np.testing.assert_allclose(stds, true_stds, rtol=0.2)
    assert w[~c, 1].std() > 3 * true_stds[1, 1]


@pytest.mark.parametrize(
    "w, cov, k, match",
    [
        (np.zeros((5, 2)), np.zeros((5, 2, 3)), 1, "covariances"),
        (np.full((5, 1), np.nan), np.ones((5, 1, 1)), 1, "NaN"),
        (np.zeros((5, 1)), np.ones((5, 1, 1)), 6, "components"),
    ],
)
def test_bad_input_is_named(w, cov, k, match):
    with pytest.raises(ValueError, match=match):
        deconvolve(w, cov, k)
