"""The image decoder `p(f | c, z)` against a linear-Gaussian model of features, whose
likelihood and whose posterior over the component are known in closed form."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.stats import multivariate_normal

from inverse_games.inference import FeatureDecoder, fit_feature_decoder

jax.config.update("jax_enable_x64", True)

K, L, F = 2, 2, 6
MEANS = np.array([[-0.5, 0.0], [0.5, 0.0]])  # p(z | c)
STDS = np.full((K, L), 0.2)
SIGMA = 0.3  # the features' noise
RNG = np.random.default_rng(0)
A = RNG.normal(0.0, 0.25, (K, F)) + np.array([[2.0], [2.5]])  # the component's look
B = RNG.normal(0.0, 0.3, (L, F))  # what the latent adds


def _data(n, rng):
    c = rng.integers(0, K, n)
    z = MEANS[c] + STDS[c] * rng.standard_normal((n, L))
    f = A[c] + z @ B + SIGMA * rng.standard_normal((n, F))
    return f, c, z


def _log_evidence(f):
    """`log p(f | c)` `(n, K)`: the marginal of `f` given `c` is Gaussian,
    `N(A_c + mu_c B, SIGMA^2 I + B^T diag(std_c^2) B)`."""
    covs = [SIGMA**2 * np.eye(F) + B.T @ np.diag(STDS[c] ** 2) @ B for c in range(K)]
    return np.stack(
        [multivariate_normal(A[c] + MEANS[c] @ B, covs[c]).logpdf(f) for c in range(K)], axis=1
    )


def _exact_log_posterior(f):
    """`log p(c | f)` `(n, K)` (p(c) is uniform)."""
    logs = _log_evidence(f)
    return logs - np.logaddexp(logs[:, :1], logs[:, 1:])


@pytest.fixture(scope="module")
def fitted():
    rng = np.random.default_rng(1)
    f, c, z = _data(4000, rng)
    val = _data(300, rng)
    decoder = FeatureDecoder(K, L, f.mean(0), f.std(0), widths=(64,), key=jax.random.PRNGKey(0))
    fit = fit_feature_decoder(
        decoder, f, c, z, key=jax.random.PRNGKey(1), steps=1200, learning_rate=6e-3,
        validation=val, check_every=500,
    )  # fmt: skip
    return fit.model, val, fit.validation


def test_the_decoder_recovers_the_mean_and_the_noise(fitted):
    decoder, (f, c, z), val_losses = fitted
    std = np.asarray(decoder.std)
    assert np.all(np.abs(std / SIGMA - 1.0) < 0.1), std
    mean = np.asarray(jax.vmap(decoder.mean)(jnp.asarray(c), jnp.asarray(z)))
    assert np.sqrt(np.mean((mean - (A[c] + z @ B)) ** 2)) < 0.05
    # Its held-out likelihood per example matches the true model's to within 0.05 nats
    # per feature (the fit's loss is in normalised units: compare in raw ones here).
    ll = np.asarray(
        jax.vmap(decoder.log_likelihood)(jnp.asarray(f), jnp.asarray(c), jnp.asarray(z))
    )
    true_ll = multivariate_normal.logpdf(
        (f - A[c] - z @ B) / SIGMA, np.zeros(F)
    ).sum() - F * np.log(SIGMA) * len(f)
    assert abs(ll.mean() - true_ll / len(f)) / F < 0.05
    # Early stopping returns the best of the checks, and the fit improved on the start.
    assert val_losses[0][1] > min(v for _, v in val_losses) + 0.3


def test_bayes_over_the_decoder_gives_the_exact_posterior_of_the_component(fitted):
    decoder, (f, _, _), _ = fitted
    exact = np.exp(_exact_log_posterior(f))[:, 1]
    assert 0.2 < np.mean((exact > 0.05) & (exact < 0.95))  # the problem is not trivial
    keys = jax.random.split(jax.random.PRNGKey(2), len(f))
    log_e = jax.vmap(
        lambda x, k: decoder.log_evidence(x, jnp.asarray(MEANS), jnp.asarray(STDS), key=k, n=512)
    )(jnp.asarray(f), keys)
    model = np.asarray(jax.nn.softmax(log_e, axis=1))[:, 1]
    assert np.mean(np.abs(model - exact)) < 0.03
    # The evidence itself, per frame, against the closed form
    marg = _log_evidence(f)
    assert np.median(np.abs(np.asarray(log_e) - marg)) < 0.3


def test_bad_inputs_are_refused():
    d = FeatureDecoder(K, L, np.zeros(F), np.ones(F), key=jax.random.PRNGKey(0))
    with pytest.raises(ValueError, match="feature_std"):
        FeatureDecoder(K, L, np.zeros(F), np.zeros(F), key=jax.random.PRNGKey(0))
    f, c, z = _data(10, np.random.default_rng(3))
    with pytest.raises(ValueError, match=r"features \(N, 6\)"):
        fit_feature_decoder(d, f[:, :5], c, z, key=jax.random.PRNGKey(0), steps=1)
    with pytest.raises(ValueError, match="components must lie in 0..1"):
        fit_feature_decoder(d, f, c + 2, z, key=jax.random.PRNGKey(0), steps=1)
    with pytest.raises(ValueError, match=r"means and stds must be \(2, L\)"):
        d.log_evidence(
            jnp.asarray(f[0]), jnp.zeros((3, L)), jnp.ones((3, L)), key=jax.random.PRNGKey(0)
        )
