"""The negative ELBO (paper eq. (elbo)) of a batch of windows.

One reparameterised sample per window and latent component:

    (m, s) = encoder(y),   z = m + s * eps,   theta = decoder(z),
    y_hat  = GameObservationModel.predict(batch, theta)                 (the game solver)
    -ELBO  = 0.5 sum(((y - y_hat) / sigma)^2) + sum(log sigma) + KL(q(z | y) || p(z)),

with `sigma` the model's observation noise per dimension (`StructuredVAE.noise_std`, in
the observation's units; fixed, or learned). The constant `0.5 k log(2 pi)` of the
Gaussian log-density is left out. Gradients reach the decoder through the equilibria by
the implicit function theorem; windows with a segment whose solve did not converge are
masked out of the loss (and counted).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, PRNGKeyArray

from ..belief._likelihood import Batch, GameObservationModel, gaussian_nll
from ..belief._model import StructuredVAE, gaussian_kl


class LossTerms(eqx.Module):
    """Per-window terms of a batch's negative ELBO and the solver's report:
    `reconstruction` is `E_q[-log p(y | theta)]` and `kl` is `KL(q(c, z | y) || p(c, z))`
    (with `K` components both are `q(c | y)`-weighted sums over the components)."""

    reconstruction: Float[Array, " B"]
    kl: Float[Array, " B"]
    used: Bool[Array, " B"]
    converged: Bool[Array, " B"]
    iterations: Array
    z: Float[Array, "B K S nz"]
    log_weights: Float[Array, "B K"]
    means: Float[Array, "B K L"]
    stds: Float[Array, "B K L"]


def negative_elbo(
    model: StructuredVAE,
    batch: Batch,
    observation_model: GameObservationModel,
    *,
    key: PRNGKeyArray,
    kl_weight: float | Float[Array, ""] = 1.0,
    noise_scale: float | Float[Array, ""] = 1.0,
) -> tuple[Float[Array, ""], LossTerms]:
    """Mean negative ELBO over the windows whose solves converged, and the per-window
    terms. Differentiable in `model` (its networks, prior weights and, when learned, its
    observation noise). `kl_weight` scales the KL term (a warm-up); `noise_scale`
    multiplies the likelihood's noise (a tempered likelihood early in training).

    One reparameterised sample of `z` per window and component; the `K` components are
    summed exactly (enumerated, weighted by `q(c | y)`), so every term is
    reparameterised and each window costs `K` predictions:

        -ELBO = sum_c q(c|y) [E[-log p(y | decode(z_c, c))] + KL(q(z|y,c) || p(z|c))]
                + KL(q(c | y) || softmax(prior_logits)).
    """
    y = batch.observations
    log_w, mean, std = jax.vmap(model.encode)(y)  # (B, K), (B, K, L)
    w = jnp.exp(log_w)
    eps = jax.random.normal(key, mean.shape, dtype=mean.dtype)
    comps = jnp.arange(model.components)
    theta = jax.vmap(jax.vmap(model.decode))(mean + std * eps, jnp.broadcast_to(comps, w.shape))
    pred = observation_model.predict(batch, theta)
    used = jnp.all(pred.converged, axis=1) & batch.valid
    # Replaced where unused so that no NaN of a failed solve can leak into the gradient
    # through the masked branch.
    y_hat = jnp.where(used[:, None, None], pred.observations, y[:, None])
    noise = model.noise_std * noise_scale
    nll = jax.vmap(lambda yy, yh: gaussian_nll(jnp.broadcast_to(yy, yh.shape), yh, noise))(
        y, y_hat
    )  # (B, K)
    recon = jnp.sum(w * nll, axis=1)
    p_mean, p_std = model.prior_gaussians
    kl_z = jax.vmap(jax.vmap(gaussian_kl), in_axes=(0, 0, None, None))(mean, std, p_mean, p_std)
    log_prior = model.prior_log_weights
    kl = jnp.sum(w * (kl_z + log_w - log_prior), axis=1)
    per_window = jnp.where(used, recon + kl_weight * kl, 0.0)
    loss = jnp.sum(per_window) / jnp.maximum(jnp.sum(used), 1)
    terms = LossTerms(
        reconstruction=recon,
        kl=kl,
        used=used,
        converged=jnp.all(pred.converged, axis=1),
        iterations=jnp.sum(pred.iterations, axis=1),
        z=jax.lax.stop_gradient(pred.z),
        log_weights=jax.lax.stop_gradient(log_w),
        means=jax.lax.stop_gradient(mean),
        stds=jax.lax.stop_gradient(std),
    )
    return loss, terms
