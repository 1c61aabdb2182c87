"""Fitting the image decoder `p(f | c, z)` (`belief.FeatureDecoder`) by maximum
likelihood on the examples' frames and their `(c, z)`."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int, PRNGKeyArray

from ..belief._feature_decoder import FeatureDecoder
from ..training._fit import FitResult, minibatch_fit


def _nll(decoder, f, c, z):
    """Mean negative log-likelihood per feature of the normalised features (the raw
    units' Jacobian is a constant, left out so that the figure reads the same for any
    scale: 1.419 for a unit Gaussian that knows nothing)."""
    log_std_raw = jnp.sum(jnp.log(decoder.feature_std))
    ll = jax.vmap(decoder.log_likelihood)(f, c, z) + log_std_raw
    return -jnp.mean(ll) / decoder.feature_dim


def fit_feature_decoder(
    decoder: FeatureDecoder,
    features: Float[Array, "N F"],
    components: Int[Array, " N"],
    latents: Float[Array, "N L"],
    *,
    key: PRNGKeyArray,
    steps: int = 3000,
    batch_size: int = 256,
    learning_rate: float = 1e-3,
    validation: tuple | None = None,
    check_every: int = 250,
    patience: int | None = None,
) -> FitResult[FeatureDecoder]:
    """Maximum likelihood of the examples' features `(N, F)` given their components
    `(N,)` and latents `(N, L)`; Adam with a cosine decay to 5%. `validation`:
    `(features, components, latents)` of held-out examples, whose loss is measured every
    `check_every` steps; the decoder of the lowest is returned (early stopping), and with
    a `patience` the fit stops that many steps after the lowest (`EarlyStopping`). The
    result (`FitResult`) holds the decoder, the losses per step and the `(step, loss)`
    validation pairs, each the mean negative log-likelihood per feature of the normalised
    features (`_nll`)."""
    f, c, z = np.asarray(features), np.asarray(components), np.asarray(latents)
    n, n_c = len(f), decoder.components
    if not (len(c) == len(z) == n > 0) or f.shape[1:] != (decoder.feature_dim,):
        raise ValueError(
            f"fit_feature_decoder: features (N, {decoder.feature_dim}), components (N,) and "
            f"latents (N, L) with N > 0, got {f.shape}, {c.shape} and {z.shape}"
        )
    if c.ndim != 1 or not np.all((c >= 0) & (c < n_c)) or not np.all(np.isfinite(f)):
        raise ValueError(
            f"fit_feature_decoder: components must lie in 0..{n_c - 1} and the features "
            "must be finite"
        )
    dtype = decoder.feature_mean.dtype
    size = min(batch_size, n)

    def sample(rng):
        idx = rng.choice(n, size, replace=False)
        return jnp.asarray(f[idx], dtype), jnp.asarray(c[idx]), jnp.asarray(z[idx], dtype)

    held_out = None
    if validation is not None:
        val = tuple(jnp.asarray(a) for a in validation)
        if not len(val[0]):
            raise ValueError("fit_feature_decoder: the validation set is empty")
        val = (val[0].astype(dtype), val[1], val[2].astype(dtype))
        held_out = lambda d: _nll(d, *val)  # noqa: E731
    return minibatch_fit(
        _nll, decoder, sample, key=key, steps=steps, learning_rate=learning_rate,
        name="fit_feature_decoder", validation=held_out, check_every=check_every,
        patience=patience,
    )  # fmt: skip
