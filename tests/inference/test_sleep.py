"""The local sleep phase: it trains the encoder alone, and trained on it alone the encoder
recovers the latents of windows the model simulates (the simulated latent is the
independent reference)."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax
from _toy import ToyLine
from test_elbo import _toy_batch

from inverse_games.inference import GameObservationModel, StructuredVAE, VAEConfig, negative_elbo
from inverse_games.inference._sleep import sleep_loss
from inverse_games.solver import SemismoothNewton

NOISE = 0.02
CONFIG = VAEConfig(
    latent_dim=1,
    components=1,
    encoder_widths=(32,),
    decoder_widths=(),
    decoder_output="affine",
    likelihood_noise=NOISE,
    learned_prior=False,
)


def _setup():
    scenario = ToyLine()
    batch, y = _toy_batch(scenario, n=16)
    # One latent component: one warm start per window and segment.
    batch = eqx.tree_at(lambda b: b.warm_starts, batch, batch.warm_starts[:, :1])
    # A decoder fixed at theta = 0.4 z: a linear-quadratic game, so y is affine in z.
    model = StructuredVAE(
        CONFIG, y.mean(0), y.std(0) + 0.1, scenario.hidden_box, key=jax.random.PRNGKey(1)
    )
    model = eqx.tree_at(
        lambda m: (m.decoder.layers[-1].weight, m.decoder.layers[-1].bias),
        model,
        (jnp.full((1, 1), 0.4), jnp.zeros(1)),
    )
    return model, batch, GameObservationModel(scenario, SemismoothNewton())


def _sleep(encoder, model, batch, om, key, spread):
    model = eqx.tree_at(lambda m: m.encoder, model, encoder)
    _, terms = negative_elbo(model, batch, om, key=key)
    return sleep_loss(model, batch, om, terms, key=jax.random.fold_in(key, 1), spread=spread)


def test_only_the_encoder_learns_from_the_sleep_phase():
    model, batch, om = _setup()
    parts = lambda m: (m.encoder, m.decoder, m.prior_means, m.prior_log_stds, m.log_noise)  # noqa: E731

    def loss(p):
        m = eqx.tree_at(parts, model, p)
        _, terms = negative_elbo(m, batch, om, key=jax.random.PRNGKey(0))
        return sleep_loss(m, batch, om, terms, key=jax.random.PRNGKey(1), spread=1.0)

    grads = eqx.filter_jit(eqx.filter_grad(loss))(parts(model))
    flat = [
        np.concatenate(
            [np.ravel(x) for x in jax.tree_util.tree_leaves(eqx.filter(g, eqx.is_array))]
        )
        for g in grads
    ]
    assert np.all(np.isfinite(flat[0])) and np.max(np.abs(flat[0])) > 1e-3
    for name, g in zip(("decoder", "prior means", "prior scales", "noise"), flat[1:], strict=True):
        assert np.all(g == 0), f"the sleep phase moved the {name}"


def test_encoder_trained_by_the_sleep_phase_recovers_simulated_latents():
    model, batch, om = _setup()
    spread = 1.0
    step_grad = eqx.filter_jit(eqx.filter_value_and_grad(_sleep))
    steps = 1500
    opt = optax.adam(optax.cosine_decay_schedule(1e-2, steps))
    encoder = model.encoder
    state = opt.init(eqx.filter(encoder, eqx.is_array))
    for i in range(steps):
        _, g = step_grad(encoder, model, batch, om, jax.random.PRNGKey(100 + i), spread)
        updates, state = opt.update(g, state)
        encoder = eqx.apply_updates(encoder, updates)
    trained = eqx.tree_at(lambda m: m.encoder, model, encoder)

    # Fresh simulated pairs: latents around the trained encoder's estimates, as in training.
    _, terms = negative_elbo(trained, batch, om, key=jax.random.PRNGKey(7))
    z = terms.means[:, 0] + spread * jax.random.normal(jax.random.PRNGKey(8), (16, 1))
    pred = om.predict(batch, jax.vmap(trained.decode)(z, jnp.zeros(16, int))[:, None])
    y = pred.observations[:, 0] + NOISE * jax.random.normal(jax.random.PRNGKey(9), (16, 8))
    _, mean, std = jax.vmap(trained.encode)(y)

    # The exact posterior of a linear-Gaussian model under the N(m, spread^2) proposal:
    # precision 1 / spread^2 + |dy/dz|^2 / noise^2 (dy/dz by forward differentiation).
    def window(zz):
        theta = jax.vmap(trained.decode)(zz, jnp.zeros(16, int))[:, None]
        return om.predict(batch, theta).observations[:, 0]

    jac = jax.jvp(window, (z,), (jnp.ones_like(z),))[1]  # (16, 8): each window's dy/dz
    exact_std = 1 / np.sqrt(1 / spread**2 + np.sum(np.asarray(jac) ** 2, 1) / NOISE**2)
    error = np.abs(np.asarray(mean[:, 0, 0] - z[:, 0]))
    assert np.median(error) < 3 * np.median(exact_std), (error, exact_std)
    ratio = np.asarray(std[:, 0, 0]) / exact_std
    assert 0.5 < np.median(ratio) < 2.0, ratio
    # Untrained, the encoder is nowhere near.
    _, mean0, _ = jax.vmap(model.encode)(y)
    assert np.median(np.abs(np.asarray(mean0[:, 0, 0] - z[:, 0]))) > 0.3
