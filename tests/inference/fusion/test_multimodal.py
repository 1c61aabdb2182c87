"""The joint fusion's multi-modal posterior against the exact one, on a problem with a closed-form
posterior and no game: a 1-D goal from a two-mode prior, a "window" `y = a g + noise`
(linear Gaussian) and "features" that show the goal's mode only (a look: `3 e_c +
noise`). Exact posteriors on a grid: `p(g | y) ∝ p(g) N(y; a g, s^2)`; with the frame,
`p(g | y, f) ∝ p(g | y) restricted to the frame's mode`; the frame alone, that mode's
prior Gaussian."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from inverse_games.inference import MultiModalVAE, StructuredVAE, VAEConfig, fit_multimodal
from inverse_games.inference.belief._empirical import with_box_prior

A = np.array([1.0, 0.6, 0.3, 0.1])
NOISE = 0.4  # the window's noise: one window leaves both modes possible, often
MEANS, STD = np.array([-0.5, 0.5]), 0.15
GRID = np.linspace(-1, 1, 2001)
F = 8


def _data(n, rng):
    c = rng.integers(0, 2, n)
    g = np.clip(MEANS[c] + STD * rng.standard_normal(n), -1, 1)
    y = g[:, None] * A + NOISE * rng.standard_normal((n, len(A)))
    f = 0.3 * rng.standard_normal((n, F))
    f[np.arange(n), c] += 3.0
    return y, f, c, g


def _exact(y, mode=None):
    """Posterior mean and mode mass on a grid (`mode` restricts to one prior component)."""
    parts = [np.exp(-0.5 * ((GRID - m) / STD) ** 2) for m in MEANS]
    prior = parts[mode] if mode is not None else parts[0] + parts[1]
    like = np.exp(-0.5 * np.sum((y[:, None, :] - GRID[None, :, None] * A) ** 2, -1) / NOISE**2)
    post = prior * like
    post /= post.sum(1, keepdims=True)
    return post @ GRID, post[:, GRID > 0].sum(1)


@pytest.fixture(scope="module")
def fitted():
    rng = np.random.default_rng(0)
    y, f, c, g = _data(20000, rng)
    yv, fv, cv, gv = _data(1000, rng)
    config = VAEConfig(
        components=2, decoder_widths=(), decoder_output="clip", likelihood_noise=NOISE
    )
    base = StructuredVAE(config, y.mean(0), y.std(0), ((-1.0,), (1.0,)), key=jax.random.PRNGKey(0))
    base = with_box_prior(base, np.array([0.5, 0.5]), MEANS[:, None], np.full((2, 1), STD))
    model = MultiModalVAE(
        base, f.mean(0), f.std(0), fusion="joint", widths=(128,), tower=32,
        key=jax.random.PRNGKey(1),
    )  # fmt: skip
    fit = fit_multimodal(
        model, y, f, c, g[:, None], key=jax.random.PRNGKey(2), steps=2000, batch_size=256,
        learning_rate=1e-3, validation=(yv, fv, cv, gv[:, None]),
    )  # fmt: skip
    return fit.model, fit.losses, fit.validation


def _moments(model, y, f):
    """Posterior mean and mass on g > 0 from 4000 samples per example."""
    keys = jax.random.split(jax.random.PRNGKey(5), len(y if y is not None else f))

    def one(yy, ff, k):
        return model.sample_posterior(yy, 4000, key=k, features=ff)[:, 0]

    s = jax.jit(jax.vmap(one, in_axes=(None if y is None else 0, None if f is None else 0, 0)))(
        None if y is None else jnp.asarray(y), None if f is None else jnp.asarray(f), keys
    )
    s = np.asarray(s)
    return s.mean(1), (s > 0).mean(1), s.std(1)


def test_each_subset_of_modalities_gives_the_exact_posterior(fitted):
    model, losses, val = fitted
    held_out = [v for _, v in val]
    assert losses[-200:].mean() < losses[:10].mean() - 1.0 and min(held_out) < held_out[0] - 1.0
    rng = np.random.default_rng(9)
    y, f, c, g = _data(200, rng)
    # The window alone: the exact posterior under the prior and the linear likelihood.
    mean, mass, _ = _moments(model, y, None)
    exact_mean, exact_mass = _exact(y)
    assert np.sqrt(np.mean((mean - exact_mean) ** 2)) < 0.04
    assert np.mean(np.abs(mass - exact_mass)) < 0.03
    # The frame alone: its mode, with that mode's prior location and width.
    mean, mass, std = _moments(model, None, f)
    assert np.mean(np.where(c == 1, mass, 1 - mass)) > 0.97
    assert np.mean(np.abs(mean - MEANS[c])) < 0.04
    np.testing.assert_allclose(np.median(std), STD, rtol=0.25)
    # Both: the window's posterior inside the frame's mode; sharper than either alone.
    mean, mass, _ = _moments(model, y, f)
    exact_both = np.array([_exact(y[i : i + 1], mode=int(c[i]))[0][0] for i in range(len(y))])
    assert np.sqrt(np.mean((mean - exact_both) ** 2)) < 0.04
    assert np.mean(np.where(c == 1, mass, 1 - mass)) > 0.97
    assert np.sqrt(np.mean((mean - g) ** 2)) < np.sqrt(np.mean((exact_mean - g) ** 2))


def test_inputs_are_checked(fitted):
    model = fitted[0]
    with pytest.raises(ValueError, match="give an observation window, features, or both"):
        model.encode()
    with pytest.raises(ValueError, match=r"observation has shape \(3,\).*\(4,\)"):
        model.encode(jnp.zeros(3))
    with pytest.raises(ValueError, match=r"features have shape \(1280,\).*\(8,\)"):
        model.encode(None, jnp.zeros(1280))
    with pytest.raises(ValueError, match="share a leading size"):
        fit_multimodal(
            model, np.zeros((3, 4)), np.zeros((2, F)), np.zeros(3, int), np.zeros((3, 1)),
            key=jax.random.PRNGKey(0), steps=1,
        )  # fmt: skip
    # The trajectory model's attributes are the base's.
    assert model.components == 2 and model.obs_dim == 4 and model.feature_dim == F


def test_windowless_examples_teach_the_frame_alone():
    """Frames seen before the first window (NaN observation rows) look different here:
    their cue is in other channels. Fitted with them, the product expert reads such a
    frame alone; fitted without them, it cannot (it never saw one)."""
    from inverse_games.inference.fusion._fit_multimodal import _validation_batch

    rng = np.random.default_rng(3)
    y, f, c, g = _data(4000, rng)
    n_early = 2000
    ce = rng.integers(0, 2, n_early)
    fe = 0.3 * rng.standard_normal((n_early, F))
    fe[np.arange(n_early), 2 + ce] += 3.0  # the early frames' cue: channels 2 and 3
    config = VAEConfig(
        components=2, decoder_widths=(), decoder_output="clip", likelihood_noise=NOISE
    )
    base = StructuredVAE(config, y.mean(0), y.std(0), ((-1.0,), (1.0,)), key=jax.random.PRNGKey(0))
    base = with_box_prior(base, np.array([0.5, 0.5]), MEANS[:, None], np.full((2, 1), STD))
    ge = np.clip(MEANS[ce] + STD * rng.standard_normal(n_early), -1, 1)
    masses = {}
    for name, extra in (("with", n_early), ("without", 0)):
        yy = np.concatenate([y, np.full((extra, len(A)), np.nan)])
        ff, cc = np.concatenate([f, fe[:extra]]), np.concatenate([c, ce[:extra]])
        gg = np.concatenate([g, ge[:extra]])[:, None]
        model = MultiModalVAE(
            base, ff.mean(0), ff.std(0) + 1e-3, fusion="product", widths=(32,), tower=16,
            key=jax.random.PRNGKey(1),
        )  # fmt: skip
        model = fit_multimodal(
            model, yy, ff, cc, gg, key=jax.random.PRNGKey(2), steps=600, batch_size=256
        ).model
        test = 0.3 * rng.standard_normal((100, F))
        tc = rng.integers(0, 2, 100)
        test[np.arange(100), 2 + tc] += 3.0
        _, mass, _ = _moments(model, None, test)
        masses[name] = float(np.mean(np.where(tc == 1, mass, 1 - mass)))
    assert masses["with"] > 0.95 and masses["without"] < 0.8
    # Held out, a windowless example is shown as a frame alone in every subset.
    batch = _validation_batch(model, (np.full((1, len(A)), np.nan), fe[:1], ce[:1], ge[:1, None]),
                              jnp.float64)  # fmt: skip
    assert np.all(np.asarray(batch[2]) == 0) and np.all(np.asarray(batch[3]) == 1)
    assert np.all(np.isfinite(np.asarray(batch[0])))
    with pytest.raises(ValueError, match="row 1 is partly NaN"):
        bad = y[:3].copy()
        bad[1, 0] = np.nan
        fit_multimodal(model, bad, f[:3], c[:3], g[:3, None], key=jax.random.PRNGKey(0), steps=1)
