"""Amortised EM: the learned prior and the encoder refitted by simulation, no ELBO gradient.

Why. Trained on the ELBO alone the intersection's belief stalls inside a mode: late
straight-on windows whose likelihood peaks at the true goal (14 to 26 nats of range along
the road) get posterior means 0.12 short of it, and late left turns sit at the box's edge
30 nats below the likelihood's peak. The decoder and the likelihood are right there; the
encoder is not. It has had a few hundred Adam steps (each one a batch of game solves and
their implicit gradients) on a badly conditioned objective, and the moment-matched prior
follows the encoder's aggregate posterior, so the two hold each other in place.

What. With the decoder and the likelihood fixed, each round

1. (E-step, neural posterior estimation) simulates one window per data window:
   `c ~ p(c)`, `z` from `p(z | c)` or, for half the windows, from it widened (a
   defensive mixture, so that goals the prior does not yet believe in are simulated
   too), `y = predict(decode(z, c)) + noise` from the data window's own segment starts,
   and fits the encoder to those pairs by importance-weighted maximum likelihood,
   `max E w log q(c, z | y)` with `w = prior / proposal <= 2`, for many cheap steps (no
   solve, no implicit gradient: the pairs are data). The weights make the optimum of
   this regression the posterior of the model itself, `p(c, z | y)`;
2. (M-step) sets the prior to the moments of the encoder's aggregate posterior over the
   real windows (`moment_matched_prior` at rate 1: the ELBO's maximiser over the prior
   for that encoder).

With an exact E-step this is EM for the prior's weights and Gaussians, which increases
the data's marginal likelihood every round; one round costs one forward solve per window
and segment (about a third of a training epoch) and a few seconds of encoder steps.
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int, PRNGKeyArray

from ..belief._likelihood import Batch, GameObservationModel
from ..belief._model import StructuredVAE, moment_matched_prior, posterior_log_density
from ._fit import FitResult, minibatch_fit
from ._result import RefitResult


class SimulatedPairs(eqx.Module):
    """Windows the model simulates, with the latents that made them (leading axis `N`).

    Attributes:
        observations: `(N, k)` simulated raw windows (prediction plus the model's noise).
        components: `(N,)` the latent component `c` of each.
        latents: `(N, L)` the latent `z` of each.
        weights: `(N,)` prior density over proposal density of each latent (the
            fitting loss's importance weights: its optimum is then the posterior under
            the prior, not under the proposal).
        converged: `(N,)` every solve of the window converged (the others are not used).
    """

    observations: Float[Array, "N k"]
    components: Int[Array, " N"]
    latents: Float[Array, "N L"]
    weights: Float[Array, " N"]
    converged: Array


def _log_normal(z, m, s):
    return jnp.sum(-0.5 * ((z - m) / s) ** 2 - jnp.log(s), axis=-1)


@eqx.filter_jit
def _simulate_chunk(model, observation_model, initial_states, known, key, spread):
    b, n_seg, _ = initial_states.shape
    k_c, k_w, k_z, k_y = jax.random.split(key, 4)
    c = jax.random.categorical(k_c, model.prior_log_weights, shape=(b,))
    means, stds = model.prior_gaussians
    m, s = means[c], stds[c]
    # Half the latents from the prior, half from it widened `spread` times (a defensive
    # mixture): the pairs also cover goals the prior does not yet believe in, and the
    # weights prior / proposal stay below 2.
    wide = jax.random.bernoulli(k_w, 0.5, (b,))
    scale = jnp.where(wide, spread, 1.0)[:, None]
    z = m + scale * s * jax.random.normal(k_z, (b, model.latent_dim), means.dtype)
    log_p = _log_normal(z, m, s)
    log_wide = _log_normal(z, m, spread * s)
    weight = jnp.exp(log_p - jnp.logaddexp(log_p, log_wide) + jnp.log(2.0))
    theta = jax.vmap(model.decode)(z, c)
    scenario = observation_model.scenario
    n_z = observation_model.game.mcp_size(means.dtype, scenario.with_hidden(known[0], theta[0]))
    batch = Batch(
        observations=jnp.zeros((b, model.obs_dim), means.dtype),
        initial_states=initial_states,
        known=known,
        warm_starts=jnp.zeros((b, 1, n_seg, n_z), means.dtype),
        valid=jnp.ones((b,), bool),
    )
    pred = observation_model.predict(batch, theta[:, None])
    y = pred.observations[:, 0]
    y = y + model.noise_std * jax.random.normal(k_y, y.shape, y.dtype)
    ok = pred.converged[:, 0] & jnp.all(jnp.isfinite(y), axis=1)
    return jnp.where(ok[:, None], y, 0.0), c, z, weight, ok


def simulate_pairs(
    model: StructuredVAE,
    observation_model: GameObservationModel,
    initial_states: Float[Array, "N S nx"],
    known: Float[Array, "N P"],
    *,
    key: PRNGKeyArray,
    spread: float = 3.0,
    chunk: int = 256,
) -> SimulatedPairs:
    """One simulated window per row of `initial_states` (the data windows' segment
    starts, `Windows.anchors`) and `known`, its component drawn from the model's prior
    and its latent from the prior's Gaussian or, for half the rows, from that Gaussian
    widened `spread` times; solved in chunks of `chunk` windows (the last one wraps
    round). The widening is per latent axis: in a latent of many dimensions the widened
    draws land where the prior has almost no density and get weights near 0 (the
    regression then learns from the prior's half; `spread = 1` is plain prior draws)."""
    initial_states, known = np.asarray(initial_states), np.asarray(known)
    n = len(initial_states)
    if initial_states.ndim != 3 or known.ndim != 2 or len(known) != n or n == 0:
        raise ValueError(
            f"simulate_pairs: initial_states (N, S, nx) and known (N, P) for the same N > 0, "
            f"got {initial_states.shape} and {known.shape}"
        )
    parts = []
    for i, a in enumerate(range(0, n, chunk)):
        idx = np.arange(a, a + chunk) % n  # the last chunk wraps round: one compiled shape
        out = _simulate_chunk(
            model,
            observation_model,
            jnp.asarray(initial_states[idx]),
            jnp.asarray(known[idx]),
            jax.random.fold_in(key, i),
            jnp.asarray(spread, jnp.result_type(float)),
        )
        keep = min(chunk, n - a)
        parts.append([np.asarray(x)[:keep] for x in out])
    return SimulatedPairs(*(jnp.asarray(np.concatenate(p)) for p in zip(*parts, strict=True)))


def _pairs_loss(encoder, model, y, c, z, w):
    model = eqx.tree_at(lambda m: m.encoder, model, encoder)
    log_q = jax.vmap(posterior_log_density, in_axes=(None, 0, 0, 0))(model, y, c, z)
    return -jnp.sum(w * log_q) / jnp.maximum(jnp.sum(w), 1e-12)


def fit_encoder(
    model: StructuredVAE,
    pairs: SimulatedPairs,
    *,
    key: PRNGKeyArray,
    steps: int = 3000,
    batch_size: int = 256,
    learning_rate: float = 1e-3,
    progress: bool = False,
) -> FitResult[StructuredVAE]:
    """The encoder trained to recover `(c, z)` from the simulated windows (the rest of
    the model unchanged): `steps` Adam steps on minibatches of `batch_size` converged
    pairs, the learning rate decaying to 5% by a cosine (`minibatch_fit`); the result's
    `model` is the whole model with the fitted encoder, its `losses` the
    `-mean log q(c, z | y)` per step. `progress`: a bar of the steps."""
    ok = np.nonzero(np.asarray(pairs.converged))[0]
    if len(ok) == 0:
        raise ValueError("fit_encoder: no simulated window converged")
    size = min(batch_size, len(ok))

    def sample(rng):
        idx = jnp.asarray(rng.choice(ok, size, replace=False))
        return (model, pairs.observations[idx], pairs.components[idx], pairs.latents[idx],
                pairs.weights[idx])  # fmt: skip

    fit = minibatch_fit(
        _pairs_loss, model.encoder, sample, key=key, steps=steps,
        learning_rate=learning_rate, name="fit_encoder", progress=progress,
        desc="fitting the encoder",
    )  # fmt: skip
    return dataclasses.replace(fit, model=eqx.tree_at(lambda m: m.encoder, model, fit.model))


@eqx.filter_jit
def _encode_all(model, y):
    return jax.vmap(model.encode)(y)


def em_prior(
    model: StructuredVAE, observations: Float[Array, "N k"], *, chunk: int = 4096
) -> StructuredVAE:
    """The prior set to the moments of the encoder's aggregate posterior over the real
    windows `observations` (`moment_matched_prior` at rate 1)."""
    parts = [
        _encode_all(model, jnp.asarray(observations[a : a + chunk]))
        for a in range(0, len(observations), chunk)
    ]
    log_w, means, stds = (jnp.concatenate(p) for p in zip(*parts, strict=True))
    return moment_matched_prior(model, log_w, means, stds, jnp.ones(len(log_w), bool), 1.0)


def refit(
    model: StructuredVAE,
    observation_model: GameObservationModel,
    observations: Float[Array, "N k"],
    initial_states: Float[Array, "N S nx"],
    known: Float[Array, "N P"],
    *,
    key: PRNGKeyArray,
    rounds: int = 4,
    steps: int = 3000,
    batch_size: int = 256,
    learning_rate: float = 1e-3,
    spread: float = 3.0,
    progress=None,
) -> RefitResult:
    """Amortised EM over the real windows (module docstring): `rounds` of simulating one
    window per data window from the prior, fitting the encoder to them (`fit_encoder`)
    and moment-matching the prior to the encoder's posteriors of the real windows
    (`em_prior`). `spread`: the proposal's widening (`simulate_pairs`). The decoder and the
    noise are not changed. `progress(round, record)`
    is called after each round. Returns the model and one record per round (the final
    fitting loss, the converged share of the simulations, the prior's weights) as a
    `RefitResult`."""
    for name, v in (("rounds", rounds), ("steps", steps), ("batch_size", batch_size)):
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise ValueError(f"refit: {name} must be a positive integer, got {v!r}")
    if not learning_rate > 0 or not spread >= 1:
        raise ValueError(
            f"refit: learning_rate must be > 0 and spread >= 1, got {learning_rate}, {spread}"
        )
    observations = np.asarray(observations)
    if not np.all(np.isfinite(observations)):
        raise ValueError("refit: observations hold NaN or infinite values")
    if observations.shape != (len(initial_states), model.obs_dim):
        raise ValueError(
            f"refit: observations {observations.shape} for {len(initial_states)} windows "
            f"of ({model.obs_dim},)"
        )
    if not model.learn_prior:
        raise ValueError("refit: the model's prior is fixed (learned_prior = false)")
    history = []
    for r in range(rounds):
        k_sim, k_fit = jax.random.split(jax.random.fold_in(key, r))
        pairs = simulate_pairs(
            model, observation_model, initial_states, known, key=k_sim, spread=spread
        )
        fit = fit_encoder(
            model,
            pairs,
            key=k_fit,
            steps=steps,
            batch_size=batch_size,
            learning_rate=learning_rate,
        )
        model, losses = em_prior(fit.model, observations), fit.losses
        record = {
            "round": r + 1,
            "fit_loss": float(np.mean(losses[-max(steps // 20, 1) :])),
            "converged": float(np.mean(np.asarray(pairs.converged))),
            "prior_weights": [float(w) for w in np.asarray(model.prior_weights)],
        }
        history.append(record)
        if progress is not None:
            progress(r, record)
    return RefitResult(model, history)
