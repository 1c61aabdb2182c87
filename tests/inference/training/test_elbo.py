"""The negative ELBO: analytic KL against Monte Carlo, gradients through the solver
against central finite differences."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _toy import ToyLine
from conftest import SMALL

from inverse_games.inference import (
    Batch,
    GameObservationModel,
    StructuredVAE,
    gaussian_kl,
    negative_elbo,
)
from inverse_games.solver import SemismoothNewton


def test_kl_matches_monte_carlo():
    key = jax.random.PRNGKey(0)
    mean = jnp.array([0.3, -1.2, 0.0])
    std = jnp.array([0.5, 1.7, 0.05])
    z = mean + std * jax.random.normal(key, (400_000, 3))
    log_q = jnp.sum(-0.5 * ((z - mean) / std) ** 2 - jnp.log(std), axis=1)
    log_p = jnp.sum(-0.5 * z**2, axis=1)
    mc = log_q - log_p
    se = float(jnp.std(mc)) / np.sqrt(len(mc))
    assert abs(float(gaussian_kl(mean, std)) - float(jnp.mean(mc))) < 4 * se
    # Zero exactly at the prior; the scale is a standard deviation, not a variance.
    assert float(gaussian_kl(jnp.zeros(3), jnp.ones(3))) == 0.0
    assert np.isclose(
        float(gaussian_kl(jnp.zeros(1), jnp.full(1, 2.0))), 0.5 * (4 - 1 - 2 * np.log(2))
    )


def _toy_batch(scenario, n=4):
    keys = jax.random.split(jax.random.PRNGKey(5), n)
    x0, params = scenario.sample_episodes(keys)
    game = scenario.game()
    from inverse_games.games import solve_games

    sol = solve_games(game, x0, params)
    states = jnp.concatenate(sol.states, axis=-1)[:, 1:]
    y = jax.vmap(scenario.observe)(states).reshape(n, -1)
    y = y + 0.05 * jax.random.normal(jax.random.PRNGKey(6), y.shape)
    n_z = sol.mcp.z.shape[1]
    return Batch(
        y, x0[:, None], params, jnp.zeros((n, SMALL.components, 1, n_z)), jnp.ones(n, bool)
    ), y


@eqx.filter_jit
def _loss(nets, model, batch, om, key):
    model = eqx.tree_at(lambda m: (m.encoder, m.decoder), model, nets)
    return negative_elbo(model, batch, om, key=key)


_grad = eqx.filter_jit(eqx.filter_grad(_loss, has_aux=True))


def _setup():
    scenario = ToyLine()
    batch, y = _toy_batch(scenario)
    model = StructuredVAE(
        SMALL, y.mean(0), y.std(0) + 0.1, scenario.hidden_box, key=jax.random.PRNGKey(1)
    )
    om = GameObservationModel(scenario, SemismoothNewton())
    return model, batch, om


def test_gradient_reaches_both_networks_and_matches_finite_differences():
    model, batch, om = _setup()
    key = jax.random.PRNGKey(2)
    nets = (model.encoder, model.decoder)
    grads, _ = _grad(nets, model, batch, om, key)
    for part, g in zip(("encoder", "decoder"), grads, strict=True):
        leaves = jax.tree_util.tree_leaves(eqx.filter(g, eqx.is_inexact_array))
        flat = jnp.concatenate([x.ravel() for x in leaves])
        assert bool(jnp.all(jnp.isfinite(flat))), part
        assert float(jnp.max(jnp.abs(flat))) > 1e-6, f"no gradient reaches the {part}"
    # Directional derivatives along random directions against central differences.
    params, static = eqx.partition(nets, eqx.is_inexact_array)
    g_params = jax.tree_util.tree_leaves(eqx.filter(grads, eqx.is_inexact_array))
    rng = np.random.default_rng(0)
    h = 1e-5
    for _ in range(3):
        direction = jax.tree_util.tree_map(
            lambda x: jnp.asarray(rng.standard_normal(x.shape)), params
        )
        plus = jax.tree_util.tree_map(lambda p, d: p + h * d, params, direction)
        minus = jax.tree_util.tree_map(lambda p, d: p - h * d, params, direction)
        f_plus, _ = _loss(eqx.combine(plus, static), model, batch, om, key)
        f_minus, _ = _loss(eqx.combine(minus, static), model, batch, om, key)
        fd = (f_plus - f_minus) / (2 * h)
        analytic = sum(
            jnp.sum(g * d)
            for g, d in zip(g_params, jax.tree_util.tree_leaves(direction), strict=True)
        )
        assert np.isclose(float(analytic), float(fd), rtol=1e-5, atol=1e-7), (analytic, fd)


def test_failed_solves_are_masked():
    model, batch, om = _setup()
    # A NaN warm start makes the solver report invalid input: two windows fail.
    warm = batch.warm_starts.at[1:3].set(jnp.nan)
    failing = eqx.tree_at(lambda b: b.warm_starts, batch, warm)
    nets = (model.encoder, model.decoder)
    key = jax.random.PRNGKey(0)
    value, terms = _loss(nets, model, failing, om, key)
    assert np.array_equal(np.asarray(terms.used), [True, False, False, True])
    # The loss is the mean over the two good windows, and so is its gradient.
    kept = eqx.tree_at(lambda b: b.valid, batch, jnp.array([True, False, False, True]))
    value_kept, _ = _loss(nets, model, kept, om, key)
    assert np.isclose(float(value), float(value_kept))
    grads, _ = _grad(nets, model, failing, om, key)
    grads_kept, _ = _grad(nets, model, kept, om, key)
    for a, b in zip(
        jax.tree_util.tree_leaves(eqx.filter(grads, eqx.is_inexact_array)),
        jax.tree_util.tree_leaves(eqx.filter(grads_kept, eqx.is_inexact_array)),
        strict=True,
    ):
        assert bool(jnp.all(jnp.isfinite(a))) and np.allclose(a, b)


def _played_windows(scenario, n=3):
    """Receding-horizon play of the toy game (the simulator) and its windows: observed
    states, each window's true states, the true parameters."""
    from inverse_games.data import extract_windows
    from inverse_games.simulation import simulate

    x0, params = scenario.sample_episodes(jax.random.split(jax.random.PRNGKey(8), n))
    played = simulate(scenario, x0, params, steps=8)
    states = np.asarray(played.states)
    obs = np.asarray(jax.vmap(scenario.observe)(played.states))
    w = scenario.horizon
    rows = [extract_windows(states[e], obs[e], w) for e in range(n)]
    y = np.concatenate([r[2] for r in rows])
    starts = [r[0] for r in rows]
    window_states = np.concatenate(
        [states[e][s[:, None] + np.arange(w)] for e, s in enumerate(starts)]
    )
    known = np.concatenate(
        [np.repeat(np.asarray(params)[e][None], len(s), 0) for e, s in enumerate(starts)]
    )
    return y, window_states, known


def test_one_step_segments_reproduce_receding_horizon_play():
    """The data are receding-horizon play. With the true goal the one-step-ahead model
    (`segment=1`) predicts every window exactly; the paper's single open-loop solve
    (`segment=None`) does not; `segment=2` is the open-loop plan from every other true
    state, each used for two steps (solved here one by one with `solve_game`)."""
    from inverse_games.games import solve_game

    scenario = ToyLine()
    y, states, known = _played_windows(scenario)
    truth = jnp.asarray(known[:, 1:])
    n, w = len(y), scenario.horizon
    game = scenario.game()
    n_z = game.mcp_size(jnp.float64, scenario.with_hidden(known[0], truth[0]))

    def predict(segment):
        om = GameObservationModel(scenario, SemismoothNewton(), segment=segment)
        anchors = states[:, :: segment or w][:, : om.segments(w)]
        s = anchors.shape[1]
        batch = Batch(
            jnp.asarray(y),
            jnp.asarray(anchors),
            jnp.asarray(known),
            jnp.zeros((n, 1, s, n_z)),
            jnp.ones(n, bool),
        )
        pred = om.predict(batch, truth[:, None])
        assert bool(jnp.all(pred.converged)) and pred.z.shape == (n, 1, s, n_z)
        return np.asarray(pred.observations[:, 0])

    assert np.max(np.abs(predict(1) - y)) < 1e-8
    assert np.max(np.abs(predict(None) - y)) > 1e-3
    by_hand = []
    for i in range(n):
        parts = []
        for a in (0, 2):
            sol = solve_game(
                game, jnp.asarray(states[i, a]), scenario.with_hidden(known[i], truth[i])
            )
            parts.append(scenario.observe(jnp.concatenate(sol.states, -1)[1:3]))
        by_hand.append(np.concatenate(parts).ravel())
    assert np.allclose(predict(2), np.stack(by_hand), atol=1e-9)
    with pytest.raises(ValueError, match="segment start"):
        om = GameObservationModel(scenario, SemismoothNewton(), segment=2)
        om.predict(
            Batch(
                jnp.asarray(y),
                jnp.asarray(states[:, :1]),
                jnp.asarray(known),
                jnp.zeros((n, 1, 1, n_z)),
                jnp.ones(n, bool),
            ),
            truth[:, None],
        )


def test_learned_noise_is_the_root_mean_squared_residual_at_its_optimum():
    """With a learned noise the ELBO's gradient in each dimension's noise vanishes where
    the noise is the root mean squared residual of that dimension (the closed-form
    maximiser of the Gaussian likelihood in sigma; with two components the residuals are
    weighted by q(c | y)), and points towards it elsewhere."""
    scenario = ToyLine()
    batch, y = _toy_batch(scenario)
    config = eqx.tree_at(lambda c: c.likelihood, SMALL, "learned")
    model = StructuredVAE(
        config, y.mean(0), y.std(0) + 0.1, scenario.hidden_box, key=jax.random.PRNGKey(1)
    )
    om = GameObservationModel(scenario, SemismoothNewton())
    key = jax.random.PRNGKey(2)

    def loss(log_noise):
        m = eqx.tree_at(lambda m: m.log_noise, model, log_noise)
        return negative_elbo(m, batch, om, key=key)[0]

    # The residuals of this key's sample (the noise does not change the sample).
    assert model.components == 2
    log_w, mean, std = jax.vmap(model.encode)(batch.observations)
    eps = jax.random.normal(key, mean.shape, dtype=mean.dtype)
    c = jnp.broadcast_to(jnp.arange(2), log_w.shape)
    theta = jax.vmap(jax.vmap(model.decode))(mean + std * eps, c)
    r = batch.observations[:, None] - om.predict(batch, theta).observations  # (B, 2, k)
    w = jnp.exp(log_w)[..., None]
    rms = jnp.sqrt(jnp.sum(w * r**2, axis=(0, 1)) / len(r))
    at_optimum = jnp.log(rms - model.min_noise)
    grad = jax.grad(loss)
    assert float(jnp.max(jnp.abs(grad(at_optimum)))) < 1e-8
    assert bool(jnp.all(grad(at_optimum - 0.5) < 0))  # too small: the step raises it
    assert bool(jnp.all(grad(at_optimum + 0.5) > 0))
    # Fixed noise: no gradient reaches it.
    fixed = StructuredVAE(
        SMALL, y.mean(0), y.std(0) + 0.1, scenario.hidden_box, key=jax.random.PRNGKey(1)
    )
    g = jax.grad(
        lambda p: negative_elbo(eqx.tree_at(lambda m: m.log_noise, fixed, p), batch, om, key=key)[0]
    )(fixed.log_noise)
    assert float(jnp.max(jnp.abs(g))) == 0.0
    assert np.allclose(fixed.noise_std, SMALL.likelihood_noise)


def test_moment_matched_prior_minimises_the_expected_kl():
    """At rate 1 the prior of each component is the q(c | y)-weighted Gaussian with the
    posteriors' first two moments, and its weight their mean responsibility: the
    maximiser of the ELBO over the prior, i.e. the minimiser of the expected KL from the
    posteriors; every perturbation of its mean or scale raises that KL. A running rate
    moves the prior part of the way."""
    from inverse_games.inference.belief._model import gaussian_kl, moment_matched_prior

    scenario = ToyLine()
    config = eqx.tree_at(lambda c: c.latent_dim, SMALL, 3)
    model = StructuredVAE(
        config, jnp.zeros(8), jnp.ones(8), scenario.hidden_box, key=jax.random.PRNGKey(0)
    )
    rng = np.random.default_rng(1)
    b, k, dim = 40, 2, 3
    log_w = jax.nn.log_softmax(jnp.asarray(rng.standard_normal((b, k))), axis=1)
    means = jnp.asarray(rng.standard_normal((b, k, dim)) + np.array([[-2.0], [3.0]]))
    stds = jnp.asarray(rng.uniform(0.1, 0.8, (b, k, dim)))
    used = jnp.asarray(rng.random(b) < 0.9)
    fitted = moment_matched_prior(model, log_w, means, stds, used, 1.0)
    w = np.exp(np.asarray(log_w)) * np.asarray(used)[:, None]
    assert np.allclose(fitted.prior_weights, w.sum(0) / w.sum(), atol=1e-12)

    def expected_kl(mu, sd):
        per = jax.vmap(jax.vmap(gaussian_kl, in_axes=(0, 0, 0, 0)), in_axes=(0, 0, None, None))(
            means, stds, mu, sd
        )  # (B, K)
        return float(jnp.sum(jnp.asarray(w) * per))

    mu, sd = fitted.prior_gaussians
    best = expected_kl(mu, sd)
    for _ in range(20):
        d_mu = 0.05 * jnp.asarray(rng.standard_normal(mu.shape))
        d_sd = jnp.exp(0.05 * jnp.asarray(rng.standard_normal(sd.shape)))
        assert expected_kl(mu + d_mu, sd) > best and expected_kl(mu, sd * d_sd) > best
    half = moment_matched_prior(model, log_w, means, stds, used, 0.5)
    assert np.allclose(half.prior_means, 0.5 * np.asarray(mu), atol=1e-12)
    # Off when the prior is not learned.
    fixed = eqx.tree_at(lambda c: c.learned_prior, config, False)
    model = StructuredVAE(
        fixed, jnp.zeros(8), jnp.ones(8), scenario.hidden_box, key=jax.random.PRNGKey(0)
    )
    same = moment_matched_prior(model, log_w, means, stds, used, 1.0)
    assert np.array_equal(same.prior_means, model.prior_means)
