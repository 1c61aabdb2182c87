"""The structured VAE's networks: encoder `q(z | y)`, decoder `z -> theta`, normaliser.

Paper, section "Auto-Encoding Bayesian Inverse Games": the encoder maps an observation
window `y` to a diagonal Gaussian over the latent `z`; the prior is `N(0, I)`; the decoder
maps `z` to the hidden game parameters `theta` (squashed into the scenario's box). The
game solver, which turns `theta` into a predicted observation, is not part of this module
(see `_elbo.py`): at inference time the posterior over `theta` is the encoder once and
the decoder per sample, with no game solve.

Convention: the encoder's second output is the *standard deviation* `s` of `q(z | y)`
(softplus + floor), used as such in the reparameterisation `z = m + s * eps` and in the
KL term `0.5 * sum(s^2 + m^2 - 1 - 2 log s)`. (The authors' code used it as a standard
deviation when sampling but as a variance in the KL.)
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, PRNGKeyArray

from ._config import VAEConfig


class MLP(eqx.Module):
    """ReLU multilayer perceptron with hidden widths `widths` (a linear last layer)."""

    layers: tuple[eqx.nn.Linear, ...]

    def __init__(self, in_size: int, out_size: int, widths: tuple[int, ...], *, key):
        sizes = (in_size, *widths, out_size)
        keys = jax.random.split(key, len(sizes) - 1)
        self.layers = tuple(
            eqx.nn.Linear(a, b, key=k) for a, b, k in zip(sizes[:-1], sizes[1:], keys, strict=True)
        )

    def __call__(self, x: Float[Array, " i"]) -> Float[Array, " o"]:
        for layer in self.layers[:-1]:
            x = jax.nn.relu(layer(x))
        return self.layers[-1](x)


class StructuredVAE(eqx.Module):
    """Encoder, decoder and the observation normaliser of a structured VAE.

    Attributes:
        encoder: MLP `(obs_dim,) -> (2 latent_dim,)`: mean and pre-softplus scale.
        decoder: MLP `(latent_dim,) -> (d,)`, squashed by tanh into `[lower, upper]`.
        obs_mean, obs_std: `(obs_dim,)` z-normalisation of observation windows (training
            windows' mean and standard deviation + 1e-5).
        lower, upper: `(d,)` the scenario's box of hidden parameters (its units).
        latent_dim, min_scale: sizes (static).

    Acts on one observation; `jax.vmap` for batches.
    """

    encoder: MLP
    decoder: MLP
    obs_mean: Float[Array, " k"]
    obs_std: Float[Array, " k"]
    lower: Float[Array, " d"]
    upper: Float[Array, " d"]
    latent_dim: int = eqx.field(static=True)
    min_scale: float = eqx.field(static=True)

    def __init__(
        self,
        config: VAEConfig,
        obs_mean: Float[Array, " k"],
        obs_std: Float[Array, " k"],
        box: tuple[tuple[float, ...], tuple[float, ...]],
        *,
        key: PRNGKeyArray,
    ):
        obs_mean, obs_std = jnp.asarray(obs_mean), jnp.asarray(obs_std)
        if obs_mean.ndim != 1 or obs_mean.shape != obs_std.shape:
            raise ValueError(
                f"StructuredVAE: obs_mean {obs_mean.shape} and obs_std {obs_std.shape} must be "
                "equal 1-D shapes"
            )
        lower, upper = (jnp.asarray(b, dtype=obs_mean.dtype) for b in box)
        if lower.ndim != 1 or lower.shape != upper.shape or not bool(jnp.all(lower < upper)):
            raise ValueError(f"StructuredVAE: hidden box must have lower < upper, got {box}")
        k_enc, k_dec = jax.random.split(key)
        self.encoder = MLP(
            obs_mean.shape[0], 2 * config.latent_dim, config.encoder_widths, key=k_enc
        )
        self.decoder = MLP(config.latent_dim, lower.shape[0], config.decoder_widths, key=k_dec)
        self.obs_mean, self.obs_std = obs_mean, obs_std
        self.lower, self.upper = lower, upper
        self.latent_dim = config.latent_dim
        self.min_scale = config.min_scale

    @property
    def obs_dim(self) -> int:
        return self.obs_mean.shape[0]

    @property
    def hidden_dim(self) -> int:
        return self.lower.shape[0]

    def astype(self, dtype) -> StructuredVAE:
        """A copy with every floating array in `dtype`. `model.astype(jnp.float32)` is the
        real-time sampler: about half the time of float64 per posterior batch on a CPU
        (random numbers and matrix products both), with samples equal to float32
        precision (training stays in float64, as the solver needs)."""
        return jax.tree_util.tree_map(
            lambda x: x.astype(dtype) if eqx.is_inexact_array(x) else x, self
        )

    def normalise(self, y: Float[Array, " k"]) -> Float[Array, " k"]:
        """Observation in z-normalised units."""
        return (y - self.obs_mean) / self.obs_std

    def encode(self, y: Float[Array, " k"]) -> tuple[Float[Array, " L"], Float[Array, " L"]]:
        """Mean and standard deviation of `q(z | y)` for a raw observation window `y`."""
        out = self.encoder(self.normalise(y))
        mean, pre = out[: self.latent_dim], out[self.latent_dim :]
        return mean, jax.nn.softplus(pre) + self.min_scale

    def decode(self, z: Float[Array, " L"]) -> Float[Array, " d"]:
        """Hidden game parameters in the scenario's units, inside `[lower, upper]`."""
        a = jnp.tanh(self.decoder(z))
        return self.lower + (self.upper - self.lower) * 0.5 * (a + 1.0)

    def sample_posterior(
        self, observation: Float[Array, " k"], n: int, *, key: PRNGKeyArray
    ) -> Float[Array, "n d"]:
        """`n` samples of the hidden parameters given one raw observation window: the
        encoder once, the decoder `n` times, no game solve. Units of the scenario."""
        observation = jnp.asarray(observation, self.obs_mean.dtype)
        if observation.shape != (self.obs_dim,):
            raise ValueError(
                f"sample_posterior: observation has shape {observation.shape}, the model "
                f"reads windows of ({self.obs_dim},)"
            )
        mean, std = self.encode(observation)
        eps = jax.random.normal(key, (n, self.latent_dim), dtype=mean.dtype)
        return jax.vmap(self.decode)(mean + std * eps)

    def sample_prior(self, n: int, *, key: PRNGKeyArray) -> Float[Array, "n d"]:
        """`n` samples of the learned prior over hidden parameters: `decode(z)`,
        `z ~ N(0, I)`."""
        eps = jax.random.normal(key, (n, self.latent_dim), dtype=self.obs_mean.dtype)
        return jax.vmap(self.decode)(eps)


def gaussian_kl(mean: Float[Array, " L"], std: Float[Array, " L"]) -> Float[Array, ""]:
    """`KL(N(mean, diag(std^2)) || N(0, I))` = `0.5 sum(std^2 + mean^2 - 1 - 2 log std)`."""
    return 0.5 * jnp.sum(std**2 + mean**2 - 1.0 - 2.0 * jnp.log(std))
