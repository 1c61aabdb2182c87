"""The latent as the box map of the hidden parameters, and a prior over `theta` set into it.

The default training (`_train_episodes.py`) learns the prior over `theta` directly (a
mixture deconvolved from episode estimates) and puts it into the model's latent: with a
linear decoder that is the box map, a Gaussian in `z` is a Gaussian in `theta`.

Why not the ELBO (measured in docs/belief.md): windows scored one at a time barely pin
the along-track goal, so the ELBO's learned prior stalled 6 to 7 prior standard
deviations from the data's goals whatever the likelihood, decoder or schedule, and EM
over windows (`refit`) did not move it either. An episode pins its goal (the car brakes
for it), and a prior fitted to episode estimates is the data's.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from ._model import StructuredVAE


def is_box_map(model: StructuredVAE) -> bool:
    """Whether the model's decoder is the box map `theta = lower + (upper - lower)(z + 1)
    / 2` (a linear decoder with identity weights on `z`, zero on the component, zero
    bias; `"clip"` or `"affine"` output), so that a Gaussian prior in `z` is a Gaussian
    over `theta`."""
    layers = model.decoder.layers
    if len(layers) != 1 or model.output == "tanh" or model.latent_dim != model.hidden_dim:
        return False
    w, b = np.asarray(layers[0].weight), np.asarray(layers[0].bias)
    eye = np.zeros_like(w)
    eye[:, : model.latent_dim] = np.eye(model.hidden_dim)
    return bool(np.allclose(w, eye) and np.allclose(b, 0.0))


def with_box_prior(
    model: StructuredVAE, weights: np.ndarray, means: np.ndarray, stds: np.ndarray
) -> StructuredVAE:
    """The model with its latent prior set to the mixture over `theta` with component
    weights `(K,)`, means and standard deviations `(K, d)` (scenario units), mapped into
    the latent through the box map (`is_box_map` must hold)."""
    if not is_box_map(model):
        raise ValueError(
            "with_box_prior: the decoder is not the box map (a linear decoder with "
            "latent_dim = the hidden dimension and a 'clip' or 'affine' output, untrained)"
        )
    lo, hi = np.asarray(model.lower), np.asarray(model.upper)
    weights, means, stds = (np.asarray(a, np.float64) for a in (weights, means, stds))
    k = model.components
    if weights.shape != (k,) or means.shape != (k, model.hidden_dim) or stds.shape != means.shape:
        raise ValueError(
            f"with_box_prior: weights ({k},), means and stds ({k}, {model.hidden_dim}), got "
            f"{weights.shape}, {means.shape}, {stds.shape}"
        )
    z_mean = 2.0 * (means - lo) / (hi - lo) - 1.0
    z_std = 2.0 * stds / (hi - lo)
    dtype = model.prior_means.dtype
    return eqx.tree_at(
        lambda m: (m.prior_logits, m.prior_means, m.prior_log_stds),
        model,
        (
            jnp.asarray(np.log(np.maximum(weights, 1e-300)), dtype),
            jnp.asarray(z_mean, dtype),
            jnp.asarray(np.log(z_std), dtype),
        ),
    )
