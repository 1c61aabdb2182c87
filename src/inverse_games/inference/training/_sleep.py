"""A local sleep phase for the encoder: simulation-based regression beside the ELBO.

Why. With a likelihood as sharp as the data's noise (0.01 in the intersection's units),
the negative ELBO of one window is badly conditioned in the goal: measured on late
intersection windows, its curvature across the lane is about 250 times that along it
(posterior standard deviations of about 0.0013 and 0.02). The reparameterised gradient
the encoder receives is then dominated by the sharp direction, and the encoder learns
the weakly identified along-track coordinate slowly or not at all: the posterior means
stall about 0.1 from the true goals (0.02 for the exact posterior under the same
likelihood) while the exact gradient at them still points at the truth (checked
against finite differences). This is an amortisation failure, not a model error.

What. For each window, draw a component `c'` from `q(c | y)` and a latent `z'` near the
encoder's estimate, `z' ~ N(m_c', max(s_c', spread * prior_std_c'))`, predict the window
`y' = predict(decode(z', c')) + noise` with the game solver (teacher forced from the same
segment starts), and train the encoder to recover `(c', z')` from `y'`:

    sleep = -mean_windows log q(c', z' | y').

This is neural posterior estimation (the sleep phase of reweighted wake-sleep) with a
local proposal: a regression whose conditioning does not depend on the likelihood's, and
whose pairs stay close to the data (a proposal from the whole prior would pair late
segment starts with goals far from any that produced them). Only the encoder learns from
it: the simulated pairs are constants, so no gradient passes through these solves and
they cost one forward solve per window and segment.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Float, PRNGKeyArray

from ..belief._likelihood import Batch, GameObservationModel
from ..belief._model import StructuredVAE, posterior_log_density
from ._elbo import LossTerms


def _pick(x, c):
    """Row `c[b]` of `x[b]` for every `b`: `(B, K, ...) -> (B, ...)`."""
    return jax.vmap(lambda xb, cb: xb[cb])(x, c)


def sleep_loss(
    model: StructuredVAE,
    batch: Batch,
    observation_model: GameObservationModel,
    terms: LossTerms,
    *,
    key: PRNGKeyArray,
    spread: float,
) -> Float[jax.Array, ""]:
    """Mean `-log q(c', z' | y')` over the windows whose wake and sleep solves converged
    (module docstring). `terms` are the wake step's (`negative_elbo`): its posteriors
    centre the proposal and its equilibria warm-start the solves. `spread`: the proposal's
    smallest standard deviation per latent axis, in units of the prior component's."""
    # Nothing of the wake step is learned through here: its posteriors only centre the
    # proposal and its equilibria only warm-start the solves.
    terms = jax.lax.stop_gradient(terms)
    k_c, k_z, k_y = jax.random.split(key, 3)
    c = jax.random.categorical(k_c, terms.log_weights)  # (B,)
    _, prior_std = model.prior_gaussians
    mean = _pick(terms.means, c)
    std = jnp.maximum(_pick(terms.stds, c), spread * jax.lax.stop_gradient(prior_std)[c])
    # The simulated latent is a target, not a function of the encoder being trained.
    z = jax.lax.stop_gradient(mean + std * jax.random.normal(k_z, mean.shape, dtype=mean.dtype))
    theta = jax.lax.stop_gradient(jax.vmap(model.decode)(z, c))
    warm = jax.vmap(lambda w, cb: w[cb][None])(terms.z, c)  # (B, 1, S, n_z)
    pred = observation_model.predict(
        eqx.tree_at(lambda b: b.warm_starts, batch, warm), theta[:, None]
    )
    used = pred.converged[:, 0] & terms.used
    noise = jax.lax.stop_gradient(model.noise_std)
    y_sim = pred.observations[:, 0] + noise * jax.random.normal(
        k_y, pred.observations[:, 0].shape, dtype=noise.dtype
    )
    # Replaced where unused: no NaN of a failed solve reaches the encoder's gradient.
    y_sim = jax.lax.stop_gradient(jnp.where(used[:, None], y_sim, batch.observations))
    log_q = jax.vmap(posterior_log_density, in_axes=(None, 0, 0, 0))(model, y_sim, c, z)
    return -jnp.sum(jnp.where(used, log_q, 0.0)) / jnp.maximum(jnp.sum(used), 1)
