"""The one minibatch fit (`minibatch_fit`) against a closed-form least-squares solution,
and its early stopping (`EarlyStopping`): the best model is kept, a patience stops the fit
that many steps after it, and a diverged fit is named."""

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from inverse_games.inference.training._fit import EarlyStopping, FitResult, minibatch_fit


def _losses(values):
    it = iter(values)
    return lambda model: next(it)


def test_the_best_model_is_kept_and_the_patience_counts_from_it():
    stop = EarlyStopping("fit", _losses([3.0, 2.0, 2.5, 2.1, 1.0]), patience=500)
    assert [stop.check(s, m) for s, m in [(0, "a"), (250, "b"), (500, "c")]] == [False] * 3
    assert stop.check(750, "d")  # 500 steps since the lowest (b, at step 250)
    assert stop.best_model == "b" and stop.best[2] == 250
    assert stop.history == [(0, 3.0), (250, 2.0), (500, 2.5), (750, 2.1)]


def test_without_a_patience_it_never_stops_and_ties_keep_the_first():
    stop = EarlyStopping("fit", _losses([1.0, 1.0, 5.0, 6.0]))
    assert not any(stop.check(s, m) for s, m in [(0, "a"), (10, "b"), (20, "c"), (9999, "d")])
    assert stop.best_model == "a"


def test_a_diverged_fit_and_a_bad_patience_are_refused():
    stop = EarlyStopping("fit_multimodal", _losses([math.nan]))
    with pytest.raises(FloatingPointError, match="fit_multimodal: the held-out loss is nan"):
        stop.check(250, "a")
    with pytest.raises(ValueError, match="patience must be an integer >= 1"):
        EarlyStopping("fit", _losses([]), patience=0)


class _Linear(eqx.Module):
    w: jax.Array


def _squared_error(model, x, y):
    return jnp.mean((x @ model.w - y) ** 2)


def _regression(n=400, seed=0):
    rng = np.random.default_rng(seed)
    x = rng.standard_normal((n, 3))
    y = x @ np.array([0.5, -1.0, 2.0]) + 0.1 * rng.standard_normal(n)
    return x, y


def test_minibatch_fit_reaches_the_least_squares_solution():
    # Independent reference: the closed-form least-squares weights of the same data.
    x, y = _regression()
    exact = np.linalg.lstsq(x, y, rcond=None)[0]

    def sample(rng):
        idx = rng.choice(len(x), 64, replace=False)
        return jnp.asarray(x[idx]), jnp.asarray(y[idx])

    fit = minibatch_fit(
        _squared_error, _Linear(jnp.zeros(3)), sample, key=jax.random.PRNGKey(0),
        steps=1500, learning_rate=0.05, name="regression",
    )  # fmt: skip
    assert isinstance(fit, FitResult) and fit.losses.shape == (1500,)
    assert fit.validation == [] and fit.best_step is None
    np.testing.assert_allclose(fit.model.w, exact, atol=0.02)
    assert fit.losses[-100:].mean() < 0.1 * fit.losses[:10].mean()


def test_minibatch_fit_keeps_the_model_of_the_lowest_held_out_loss():
    # A scripted held-out loss, lowest at its third check (step 40): the model returned
    # is the one measured there, and with a patience of 40 the fit stops at step 80.
    x, y = _regression()
    calls = []

    def held_out(model):
        calls.append(model)
        return [5.0, 4.0, 1.0, 3.0, 3.5, 2.0][len(calls) - 1]

    def sample(rng):
        return jnp.asarray(x[:32]), jnp.asarray(y[:32])

    fit = minibatch_fit(
        _squared_error, _Linear(jnp.zeros(3)), sample, key=jax.random.PRNGKey(1),
        steps=1000, learning_rate=0.01, name="regression", validation=held_out,
        check_every=20, patience=40,
    )  # fmt: skip
    assert [s for s, _ in fit.validation] == [0, 20, 40, 60, 80]
    assert fit.best_step == 40 and fit.model is calls[2]
    assert len(fit.losses) == 80
