"""The image decoder: a Gaussian likelihood of a frame's features given the latent.

`FeatureDecoder` is `p(f | c, z) = N(f; mu(c, z), diag(sigma^2))`: a ReLU MLP from the
one-hot component and the Gaussian latent to the mean of the z-normalised features, and
one learned standard deviation per feature. It is the image half of the paper's
generative model (the game decoder is the trajectory half), fitted by maximum likelihood
on the examples' frames and their `(c, z)` (`fit_feature_decoder`; the same targets as
the encoder's, the episodes' goals from their closed-loop replays).

What it gives that the encoder does not:

- the likelihood of a frame under the model (`MultiModalVAE.feature_log_likelihood`,
  `frame_log_evidence`): lower for frames unlike the fitted ones (measured in
  docs/multimodal.md: the other variant's frames are told apart with an AUROC of 0.7
  to 0.8, a weak check);
- a second route from a frame to the intent, by Bayes' rule over the generative model,
  `p(c | f) ~ p(c) p(f | c)` (`frame_log_posterior`), against which the encoder's frame
  expert (a classifier `q(c | f)`) can be checked (it is less sharp than the classifier:
  the diagonal Gaussian counts the features' correlated nuisance as independent
  evidence);
- the features the model predicts for a hypothesis (`FeatureDecoder.mean`).

The features also carry what the latent does not (where the car is in the frame, the
nuisance), which the standard deviations absorb: the decoder is a model of what the
intent changes in the features, not a renderer.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int, PRNGKeyArray

from ._early_stop import EarlyStopping
from ._model import MLP
from ._refit import _adam_step, _optimizer

LOG_2PI = float(np.log(2.0 * np.pi))


class FeatureDecoder(eqx.Module):
    """`p(f | c, z)`, diagonal Gaussian on raw features `f` `(F,)` (module docstring).
    `network`: `(K + L,) -> (F,)` the mean of the normalised features; `log_std` `(F,)`
    their log standard deviations; `feature_mean`, `feature_std` `(F,)` the normaliser."""

    network: MLP
    log_std: Float[Array, " F"]
    feature_mean: Float[Array, " F"]
    feature_std: Float[Array, " F"]
    components: int = eqx.field(static=True)

    def __init__(
        self,
        components: int,
        latent_dim: int,
        feature_mean: Float[Array, " F"],
        feature_std: Float[Array, " F"],
        *,
        widths: tuple[int, ...] = (256,),
        key: PRNGKeyArray,
    ):
        mean, std = jnp.asarray(feature_mean), jnp.asarray(feature_std)
        if mean.ndim != 1 or mean.shape != std.shape or not bool(jnp.all(std > 0)):
            raise ValueError(
                f"FeatureDecoder: feature_mean {mean.shape} and feature_std {std.shape} must "
                "be equal 1-D shapes, the standard deviations > 0"
            )
        if not (isinstance(components, int) and components >= 1 and latent_dim >= 1):
            raise ValueError(
                f"FeatureDecoder: components and latent_dim must be >= 1, got {components}, "
                f"{latent_dim}"
            )
        self.network = MLP(components + latent_dim, mean.shape[0], widths, key=key)
        self.log_std = jnp.zeros_like(mean)
        self.feature_mean, self.feature_std = mean, std
        self.components = components

    @property
    def feature_dim(self) -> int:
        return self.feature_mean.shape[0]

    def _normalised_mean(self, c, z):
        one_hot = jax.nn.one_hot(c, self.components, dtype=z.dtype)
        return self.network(jnp.concatenate([one_hot, z]))

    def mean(self, c: Int[Array, ""], z: Float[Array, " L"]) -> Float[Array, " F"]:
        """The features' mean for component `c` and latent `z`, in the features' units."""
        return self.feature_mean + self.feature_std * self._normalised_mean(c, z)

    @property
    def std(self) -> Float[Array, " F"]:
        """The features' standard deviations, in their units."""
        return self.feature_std * jnp.exp(self.log_std)

    def log_likelihood(
        self, f: Float[Array, " F"], c: Int[Array, ""], z: Float[Array, " L"]
    ) -> Float[Array, ""]:
        """`log p(f | c, z)` in nats (summed over the features)."""
        r = ((f - self.feature_mean) / self.feature_std - self._normalised_mean(c, z)) * jnp.exp(
            -self.log_std
        )
        return -jnp.sum(0.5 * r**2 + self.log_std + jnp.log(self.feature_std) + 0.5 * LOG_2PI)

    def log_evidence(
        self,
        f: Float[Array, " F"],
        means: Float[Array, "K L"],
        stds: Float[Array, "K L"],
        *,
        key: PRNGKeyArray,
        n: int = 256,
    ) -> Float[Array, " K"]:
        """`log p(f | c)` per component `(K,)` (nats) under the latent prior
        `p(z | c) = N(means[c], diag(stds[c]^2))`: the likelihood averaged over `n` draws
        of each (a log-mean-exp; the same draws shifted and scaled for every component).
        """
        if means.shape != (self.components, means.shape[-1]) or stds.shape != means.shape:
            raise ValueError(
                f"FeatureDecoder.log_evidence: means and stds must be ({self.components}, L), "
                f"got {means.shape} and {stds.shape}"
            )
        eps = jax.random.normal(key, (n, *means.shape), means.dtype)
        z = means + stds * eps  # (n, K, L)
        per_c = jax.vmap(self.log_likelihood, in_axes=(None, 0, 0))
        ll = jax.vmap(per_c, in_axes=(None, None, 0))(f, jnp.arange(self.components), z)
        return jax.nn.logsumexp(ll, axis=0) - jnp.log(n)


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
) -> tuple[FeatureDecoder, Float[np.ndarray, " steps"], list[tuple[int, float]]]:
    """Maximum likelihood of the examples' features `(N, F)` given their components
    `(N,)` and latents `(N, L)`; Adam with a cosine decay to 5%. `validation`:
    `(features, components, latents)` of held-out examples, whose loss is measured every
    `check_every` steps; the decoder of the lowest is returned (early stopping), and with
    a `patience` the fit stops that many steps after the lowest (`EarlyStopping`). Returns
    the decoder, the losses per step and the `(step, loss)` validation pairs, each the
    mean negative log-likelihood per feature of the normalised features (`_nll`)."""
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
    optimizer = _optimizer(float(learning_rate), int(steps))  # Adam, cosine decay to 5%
    opt_state = optimizer.init(eqx.filter(decoder, eqx.is_array))
    rng = np.random.default_rng(int(jax.random.randint(key, (), 0, 2**31 - 1)))
    size = min(batch_size, n)
    losses = []
    if validation is not None:
        val = tuple(jnp.asarray(a) for a in validation)
        if not len(val[0]):
            raise ValueError("fit_feature_decoder: the validation set is empty")
        val = (val[0].astype(dtype), val[1], val[2].astype(dtype))
        stopping = EarlyStopping("fit_feature_decoder", lambda d: _nll(d, *val), patience)
    for step in range(int(steps) + 1):
        if validation is not None and (step % check_every == 0 or step == steps):
            if stopping.check(step, decoder):
                break
        if step == steps:
            break
        idx = rng.choice(n, size, replace=False)
        decoder, opt_state, loss = _adam_step(
            _nll, decoder, opt_state, optimizer, jnp.asarray(f[idx], dtype),
            jnp.asarray(c[idx]), jnp.asarray(z[idx], dtype),
        )  # fmt: skip
        losses.append(loss)
    if validation is None:
        return decoder, np.asarray(jnp.stack(losses)), []
    return stopping.best_model, np.asarray(jnp.stack(losses)), stopping.history
