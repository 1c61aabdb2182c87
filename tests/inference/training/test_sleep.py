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
from inverse_games.inference.training._sleep import sleep_loss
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


@eqx.filter_jit
def _wake_terms(model, batch, om, key):
    return negative_elbo(model, batch, om, key=key)[1]


def _parts(m):
    return (m.encoder, m.decoder, m.prior_means, m.prior_log_stds, m.log_noise)


def _sleep(args, model, batch, om, key, spread):
    """The sleep loss as a function of the model's trained parts and the wake terms."""
    parts, terms = args
    return sleep_loss(eqx.tree_at(_parts, model, parts), batch, om, terms, key=key, spread=spread)


# One compiled gradient for both tests (the solves make compiling the slow part).
_sleep_grad = eqx.filter_jit(eqx.filter_value_and_grad(_sleep))


def test_only_the_encoder_learns_from_the_sleep_phase():
    model, batch, om = _setup()
    terms = _wake_terms(model, batch, om, jax.random.PRNGKey(0))
    # The wake terms are differentiated too: in training they come from the same graph.
    _, (grads, g_terms) = _sleep_grad(
        (_parts(model), terms), model, batch, om, jax.random.PRNGKey(1), 1.0
    )
    flat = [
        np.concatenate(
            [np.ravel(x) for x in jax.tree_util.tree_leaves(eqx.filter(g, eqx.is_array))]
        )
        for g in grads
    ]
    assert np.all(np.isfinite(flat[0])) and np.max(np.abs(flat[0])) > 1e-3
    for name, g in zip(("decoder", "prior means", "prior scales", "noise"), flat[1:], strict=True):
        assert np.all(g == 0), f"the sleep phase moved the {name}"
    for g in jax.tree_util.tree_leaves(eqx.filter(g_terms, eqx.is_inexact_array)):
        assert np.all(np.asarray(g) == 0), "a gradient reached the wake step's terms"


def test_encoder_trained_by_the_sleep_phase_recovers_simulated_latents():
    model, batch, om = _setup()
    spread = 1.0
    steps = 700
    opt = optax.adam(optax.cosine_decay_schedule(2e-2, steps))
    state = opt.init(eqx.filter(model.encoder, eqx.is_array))
    # The proposal is centred on the untrained encoder's estimates (in `train` it follows
    # the encoder; fixed here, the test checks the regression itself and costs half).
    terms = _wake_terms(model, batch, om, jax.random.PRNGKey(7))
    for i in range(steps):
        key = jax.random.PRNGKey(100 + i)
        _, (grads, _) = _sleep_grad(
            (_parts(model), terms), model, batch, om, jax.random.fold_in(key, 1), spread
        )
        updates, state = opt.update(grads[0], state)
        model = eqx.tree_at(lambda m: m.encoder, model, eqx.apply_updates(model.encoder, updates))
    trained = model
    untrained, _, _ = _setup()

    # Fresh simulated pairs from the same proposal.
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
    _, mean0, _ = jax.vmap(untrained.encode)(y)
    assert np.median(np.abs(np.asarray(mean0[:, 0, 0] - z[:, 0]))) > 0.3
