"""Amortised EM (`refit`) on the toy line, whose observation is affine in the goal: the
exact posterior under any Gaussian-mixture prior is then a closed form, the independent
reference for the refitted encoder, and the data's true goals are the reference for the
refitted prior."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _toy import ToyLine
from test_elbo import _toy_batch

from inverse_games.inference import GameObservationModel, StructuredVAE, VAEConfig
from inverse_games.inference.training._refit import refit, simulate_pairs
from inverse_games.solver import SemismoothNewton

NOISE = 0.05  # the toy batch's observation noise
SLOPE = 0.4  # the fixed decoder: theta = SLOPE * z
CONFIG = VAEConfig(
    latent_dim=1,
    components=2,
    encoder_widths=(32,),
    decoder_widths=(),
    decoder_output="affine",
    likelihood_noise=NOISE,
)


def _setup(n=64):
    scenario = ToyLine()
    batch, y = _toy_batch(scenario, n=n)
    model = StructuredVAE(
        CONFIG, y.mean(0), y.std(0) + 0.1, scenario.hidden_box, key=jax.random.PRNGKey(1)
    )
    # A prior as an ELBO run leaves it: one component per mode, each 0.2 from the data's
    # and twice as wide (EM for a mixture separates broad, overlapping components slowly).
    model = eqx.tree_at(
        lambda m: (m.decoder.layers[-1].weight, m.decoder.layers[-1].bias, m.prior_means),
        model,
        (jnp.array([[SLOPE, 0.0, 0.0]]), jnp.zeros(1), jnp.array([[-0.75], [0.75]])),
    )
    model = eqx.tree_at(lambda m: m.prior_log_stds, model, jnp.full((2, 1), np.log(0.5)))
    om = GameObservationModel(scenario, SemismoothNewton())
    truth = np.asarray(batch.known)[:, 1]
    return model, batch, y, om, truth


def _exact_posterior_means(model, batch, y, om):
    """Posterior means of the goal under the model's prior (a mixture of Gaussians in
    theta) and the affine-Gaussian likelihood `y = a + J theta + noise`."""

    def predict(theta):
        warm = jnp.zeros((len(y), 1) + batch.warm_starts.shape[2:])
        b = eqx.tree_at(lambda b: b.warm_starts, batch, warm)
        return om.predict(b, theta[:, None, None]).observations[:, 0]

    a = np.asarray(predict(jnp.zeros(len(y))))
    jac = np.asarray(jax.jvp(predict, (jnp.zeros(len(y)),), (jnp.ones(len(y)),))[1])
    lam = np.sum(jac**2, 1) / NOISE**2  # likelihood precision in theta
    mu_l = np.sum(jac * (np.asarray(y) - a), 1) / np.sum(jac**2, 1)
    means, stds = (np.asarray(x)[:, 0] for x in model.prior_gaussians)
    mu_c, v_c = SLOPE * means, (SLOPE * stds) ** 2
    w = np.asarray(model.prior_weights)
    log_r = np.log(w) - 0.5 * (mu_l[:, None] - mu_c) ** 2 / (v_c + 1 / lam[:, None])
    log_r -= 0.5 * np.log(v_c + 1 / lam[:, None])
    r = np.exp(log_r - log_r.max(1, keepdims=True))
    r /= r.sum(1, keepdims=True)
    post = (lam[:, None] * mu_l[:, None] + mu_c / v_c) / (lam[:, None] + 1 / v_c)
    return np.sum(r * post, 1), 1 / np.sqrt(lam)


def _encoder_means(model, y):
    log_w, means, _ = jax.vmap(model.encode)(y)
    return np.asarray(jnp.sum(jnp.exp(log_w) * SLOPE * means[..., 0], 1))


def test_the_proposal_weights_are_prior_over_proposal():
    model, batch, _, om, _ = _setup()
    pairs = simulate_pairs(
        model, om, batch.initial_states, batch.known, key=jax.random.PRNGKey(0), spread=3.0
    )
    z, c, w = (np.asarray(x) for x in (pairs.latents[:, 0], pairs.components, pairs.weights))
    m, s = np.asarray(model.prior_means)[c, 0], np.exp(np.asarray(model.prior_log_stds))[c, 0]
    p = np.exp(-0.5 * ((z - m) / s) ** 2) / s
    wide = np.exp(-0.5 * ((z - m) / (3 * s)) ** 2) / (3 * s)
    assert np.allclose(w, p / (0.5 * p + 0.5 * wide))
    assert np.all(w <= 2.0) and np.all(np.asarray(pairs.converged))
    with pytest.raises(ValueError, match="initial_states"):
        simulate_pairs(model, om, batch.initial_states[0], batch.known, key=jax.random.PRNGKey(0))


def test_refit_moves_the_prior_to_the_goals_and_the_encoder_to_the_exact_posterior():
    model, batch, y, om, truth = _setup()
    obs, x0, known = (np.asarray(a) for a in (y, batch.initial_states, batch.known))
    before = np.abs(_encoder_means(model, y) - _exact_posterior_means(model, batch, y, om)[0])
    result = refit(model, om, obs, x0, known, key=jax.random.PRNGKey(3), rounds=2, steps=800)
    fitted, history = result.model, result.rounds
    assert len(history) == 2 and all(h["converged"] == 1.0 for h in history)

    # The prior: one component per mode of the data's goals, where they are.
    means = SLOPE * np.asarray(fitted.prior_means)[:, 0]
    order = np.argsort(means)
    for c, side in zip(order, (truth < 0, truth > 0), strict=True):
        assert abs(means[c] - truth[side].mean()) < 0.05, (means, truth[side].mean())
        assert abs(float(fitted.prior_weights[c]) - side.mean()) < 0.1

    # The encoder: the exact posterior mean under the refitted prior.
    exact, exact_std = _exact_posterior_means(fitted, batch, y, om)
    error = np.abs(_encoder_means(fitted, y) - exact)
    assert np.median(error) < np.median(exact_std), (error, exact_std)
    assert np.median(before) > 5 * np.median(exact_std)
