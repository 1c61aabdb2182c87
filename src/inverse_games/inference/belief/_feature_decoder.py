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

from ._model import MLP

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
