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
import numpy as np
from jaxtyping import Array, Float, Int, PRNGKeyArray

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
    """Encoder, decoder, latent prior and the observation normaliser of a structured VAE.

    The latent is a component `c` of `K` (`config.components`) and a Gaussian `z`:
    prior `c ~ Categorical(softmax(prior_logits))`, `z ~ N(mu_c, diag(sigma_c^2))`, and
    `theta = decode(z, c)`. With `K = 1` and `N(0, I)` this is the paper's model. Why
    `K > 1`: a continuous decoder maps the connected Gaussian to a connected set, so one
    Gaussian latent cannot give two separate modes (a left turn and going straight):
    some mass always lies on a bridge between them. With a component per mode the
    decoder maps each component to its own mode, and the prior's mode weights are
    learned (`prior_weights`).

    Attributes:
        encoder: MLP `(obs_dim,) -> (K (2 L + 1),)`: per component the mean and
            pre-softplus scale of `q(z | y, c)`, and the logit of `q(c | y)`.
        decoder: MLP `(L + K,) -> (d,)` (input `z` and the one-hot `c`; `(L,)` for
            `K = 1`), squashed by tanh into `[lower, upper]`, or mapped affinely
            (`-1 .. 1` to `lower .. upper`), clipped or not (`output`,
            `VAEConfig.decoder_output`).
        prior_logits: `(K,)` log weights of the prior's components (learned).
        prior_means, prior_log_stds: `(K, L)` each component's Gaussian `p(z | c)`
            (`N(0, I)` unless `learn_prior`; `prior_gaussians`).
        learn_prior: the prior (weights, means, scales) is fitted to the aggregate
            posterior by moment matching during training (`moment_matched_prior`), not
            by gradient steps: the ELBO's maximiser over the prior given the encoder.
            Why: a gradient step moves each parameter by about the learning rate (Adam),
            so a prior that must travel several units in `z` lags far behind the
            posteriors for the whole run, and the decoded prior then has mass where no
            posterior is (measured on the toy line: posteriors at the right goals,
            learned prior modes 40% of the way towards each other).
        obs_mean, obs_std: `(obs_dim,)` z-normalisation of observation windows (training
            windows' mean and standard deviation + 1e-5).
        lower, upper: `(d,)` the scenario's box of hidden parameters (its units).
        log_noise: `(k,)` log standard deviation of the likelihood's observation noise,
            per observation dimension, in the observation's units (`noise_std`).
        latent_dim, components, min_scale: sizes (static).
        learn_noise: whether `log_noise` is trained (static); `min_noise` is then a
            floor added to it.

    Acts on one observation; `jax.vmap` for batches.
    """

    encoder: MLP
    decoder: MLP
    prior_logits: Float[Array, " K"]
    prior_means: Float[Array, "K L"]
    prior_log_stds: Float[Array, "K L"]
    obs_mean: Float[Array, " k"]
    obs_std: Float[Array, " k"]
    lower: Float[Array, " d"]
    upper: Float[Array, " d"]
    log_noise: Float[Array, " k"]
    latent_dim: int = eqx.field(static=True)
    components: int = eqx.field(static=True)
    min_scale: float = eqx.field(static=True)
    learn_noise: bool = eqx.field(static=True)
    min_noise: float = eqx.field(static=True)
    learn_prior: bool = eqx.field(static=True)
    output: str = eqx.field(static=True)

    def __init__(
        self,
        config: VAEConfig,
        obs_mean: Float[Array, " k"],
        obs_std: Float[Array, " k"],
        box: tuple[tuple[float, ...], tuple[float, ...]],
        *,
        key: PRNGKeyArray,
        noise: Float[Array, " k"] | float | None = None,
    ):
        """`noise`: the likelihood's observation noise (standard deviation per dimension,
        or one for all, in the observation's units); its initial value when
        `config.likelihood == "learned"`. Default: `initial_noise(config, 0, obs_std)`
        (the configured noise, or the authors' `obs_std * sqrt(likelihood_variance)`)."""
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
        n_c, n_d = config.components, lower.shape[0]
        n_l = n_d if config.latent_dim is None else config.latent_dim
        width = n_c * 2 * n_l + (n_c if n_c > 1 else 0)
        self.encoder = MLP(obs_mean.shape[0], width, config.encoder_widths, key=k_enc)
        inputs = n_l + (n_c if n_c > 1 else 0)
        self.decoder = MLP(inputs, n_d, config.decoder_widths, key=k_dec)
        if not config.decoder_widths and n_l == n_d and config.decoder_output != "tanh":
            # A linear decoder starts as the box map: z = -1 .. 1 per axis spans the box,
            # so a Gaussian prior in z is the same Gaussian (rescaled) over theta.
            eye = jnp.zeros((n_d, inputs), obs_mean.dtype).at[:, :n_l].set(jnp.eye(n_d))
            self.decoder = eqx.tree_at(
                lambda d: (d.layers[0].weight, d.layers[0].bias),
                self.decoder,
                (eye, jnp.zeros((n_d,), obs_mean.dtype)),
            )
        self.prior_logits = jnp.zeros((n_c,), obs_mean.dtype)
        self.prior_means = jnp.zeros((n_c, n_l), obs_mean.dtype)
        self.prior_log_stds = jnp.zeros((n_c, n_l), obs_mean.dtype)
        self.learn_prior = config.learned_prior
        self.output = config.decoder_output
        self.obs_mean, self.obs_std = obs_mean, obs_std
        self.lower, self.upper = lower, upper
        self.latent_dim = n_l
        self.components = n_c
        self.min_scale = config.min_scale
        self.learn_noise = config.likelihood == "learned"
        self.min_noise = config.min_noise if self.learn_noise else 0.0
        if noise is None:
            if config.likelihood == "noise" and config.likelihood_noise is None:
                raise ValueError(
                    "StructuredVAE: config.likelihood = 'noise' uses the data's observation "
                    "noise; pass noise= (its standard deviation) or set likelihood_noise"
                )
            noise = initial_noise(config, 0.0, obs_std)
        noise = jnp.broadcast_to(jnp.asarray(noise, obs_std.dtype), obs_std.shape)
        if not bool(jnp.all(noise > self.min_noise)):
            raise ValueError(
                f"StructuredVAE: the observation noise must exceed the floor min_noise = "
                f"{self.min_noise} in every dimension, got min {float(jnp.min(noise))}"
            )
        self.log_noise = jnp.log(noise - self.min_noise)

    @property
    def obs_dim(self) -> int:
        return self.obs_mean.shape[0]

    @property
    def hidden_dim(self) -> int:
        return self.lower.shape[0]

    @property
    def noise_std(self) -> Float[Array, " k"]:
        """`(k,)` the likelihood's observation-noise standard deviations (observation
        units); constant unless learned (then `min_noise + exp(log_noise)`)."""
        noise = self.min_noise + jnp.exp(self.log_noise)
        return noise if self.learn_noise else jax.lax.stop_gradient(noise)

    @property
    def prior_log_weights(self) -> Float[Array, " K"]:
        """`(K,)` log weights of the prior's components (moment-matched when
        `learn_prior`: no gradient reaches them then)."""
        logits = jax.lax.stop_gradient(self.prior_logits) if self.learn_prior else self.prior_logits
        return jax.nn.log_softmax(logits)

    @property
    def prior_weights(self) -> Float[Array, " K"]:
        """`(K,)` the prior's component weights."""
        return jnp.exp(self.prior_log_weights)

    @property
    def prior_gaussians(self) -> tuple[Float[Array, "K L"], Float[Array, "K L"]]:
        """Mean and standard deviation `(K, L)` of each component's Gaussian `p(z | c)`
        (constants of the gradient: fixed, or moment-matched)."""
        mean, std = self.prior_means, jnp.exp(self.prior_log_stds)
        return jax.lax.stop_gradient(mean), jax.lax.stop_gradient(std)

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

    def encode(
        self, y: Float[Array, " k"]
    ) -> tuple[Float[Array, " K"], Float[Array, "K L"], Float[Array, "K L"]]:
        """`q(c, z | y)` for a raw observation window `y`: the log-probabilities `(K,)` of
        the components, and per component the mean and standard deviation `(K, L)` of
        the Gaussian `q(z | y, c)`."""
        return self.split(self.encoder(self.normalise(y)))

    def split(self, out: Float[Array, " o"]):
        """An encoder's raw output `(K (2 L + 1),)` as `q(c, z | .)`: log component
        probabilities `(K,)`, means and standard deviations `(K, L)` (`encode`)."""
        n_c, n_l = self.components, self.latent_dim
        gauss = out[: n_c * 2 * n_l].reshape(n_c, 2, n_l)
        logits = out[n_c * 2 * n_l :] if n_c > 1 else jnp.zeros((1,), out.dtype)
        std = jax.nn.softplus(gauss[:, 1]) + self.min_scale
        return jax.nn.log_softmax(logits), gauss[:, 0], std

    def decode(self, z: Float[Array, " L"], c: Int[Array, ""] | int = 0) -> Float[Array, " d"]:
        """Hidden game parameters of latent `z` in component `c`, in the scenario's units,
        inside `[lower, upper]`."""
        x = z
        if self.components > 1:
            x = jnp.concatenate([z, jax.nn.one_hot(c, self.components, dtype=z.dtype)])
        out = self.decoder(x)
        if self.output == "tanh":
            out = jnp.tanh(out)
        elif self.output == "clip":
            # Straight through: the value is clipped, the gradient is the identity's.
            out = out + jax.lax.stop_gradient(jnp.clip(out, -1.0, 1.0) - out)
        return self.lower + (self.upper - self.lower) * 0.5 * (out + 1.0)

    def _sample(self, log_w, means, stds, n, key):
        k_c, k_z = jax.random.split(key)
        if self.components > 1:
            c = jax.random.categorical(k_c, log_w, shape=(n,))
        else:
            c = jnp.zeros((n,), jnp.int32)
        eps = jax.random.normal(k_z, (n, self.latent_dim), dtype=means.dtype)
        return jax.vmap(self.decode)(means[c] + stds[c] * eps, c)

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
        return self._sample(*self.encode(observation), n, key)

    def sample_prior(self, n: int, *, key: PRNGKeyArray) -> Float[Array, "n d"]:
        """`n` samples of the learned prior over hidden parameters: `decode(z, c)`, with
        `c` drawn by `prior_weights` and `z ~ N(0, I)`."""
        means, stds = self.prior_gaussians
        return self._sample(self.prior_log_weights, means, stds, n, key)


def initial_noise(model_config: VAEConfig, dataset_noise: float, obs_std) -> np.ndarray:
    """`(k,)` the likelihood's observation noise (its start when learned), in the
    observation's units, from the configuration and the dataset's recorded noise
    (`VAEConfig.likelihood`)."""
    obs_std = np.asarray(obs_std, dtype=np.float64)
    if model_config.likelihood == "authors":
        return obs_std * np.sqrt(model_config.likelihood_variance)
    noise = model_config.likelihood_noise
    if noise is None and dataset_noise > 0:
        noise = dataset_noise
    if noise is None:
        if model_config.likelihood == "noise":
            raise ValueError(
                "[model] likelihood = 'noise' takes the dataset's observation noise, and "
                "this dataset has none (generated without --noise); set [model] "
                "likelihood_noise, or generate the data with --noise"
            )
        return np.maximum(0.1 * obs_std, 2 * model_config.min_noise)
    return np.full(obs_std.shape, float(noise))


def posterior_log_density(
    model: StructuredVAE, y: Float[Array, " k"], c: Int[Array, ""], z: Float[Array, " L"]
) -> Float[Array, ""]:
    """`log q(c, z | y)` of the model's encoder."""
    return mixture_log_density(*model.encode(y), c, z)


def mixture_log_density(
    log_weights: Float[Array, " K"],
    means: Float[Array, "K L"],
    stds: Float[Array, "K L"],
    c: Int[Array, ""],
    z: Float[Array, " L"],
) -> Float[Array, ""]:
    """`log w_c + log N(z; means[c], diag(stds[c]^2))` of a mixture of diagonal Gaussians
    (an encoder's output, `encode`)."""
    m, s = means[c], stds[c]
    return log_weights[c] + jnp.sum(
        -0.5 * ((z - m) / s) ** 2 - jnp.log(s) - 0.5 * jnp.log(2 * jnp.pi)
    )


def moment_matched_prior(
    model: StructuredVAE,
    log_weights: Float[Array, "B K"],
    means: Float[Array, "B K L"],
    stds: Float[Array, "B K L"],
    used: Array,
    rate: float | Float[Array, ""],
) -> StructuredVAE:
    """The prior moved by `rate` towards the moments of a batch's posteriors `q(c, z | y)`
    (rows where `used` holds): each component's weight towards the mean of `q(c | y)`,
    its mean and variance per latent axis towards the `q(c | y)`-weighted mean and
    variance of the Gaussians `q(z | y, c)`. At `rate = 1` over all the data this is the
    ELBO's exact maximiser over a prior of this form (for a fixed encoder, the expected
    KL to a Gaussian is smallest at the moment-matched one); a running rate averages it
    over the last `1 / rate` batches. Unchanged when `learn_prior` is off."""
    if not model.learn_prior:
        return model
    w = jnp.exp(log_weights) * used[:, None]  # (B, K)
    total = jnp.maximum(jnp.sum(w, axis=0), 1e-12)  # (K,)
    m1 = jnp.einsum("bk,bkl->kl", w, means) / total[:, None]
    m2 = jnp.einsum("bk,bkl->kl", w, stds**2 + means**2) / total[:, None]
    share = total / jnp.maximum(jnp.sum(total), 1e-12)
    old_mean, old_std = model.prior_means, jnp.exp(model.prior_log_stds)
    new_mean = (1 - rate) * old_mean + rate * m1
    second = (1 - rate) * (old_std**2 + old_mean**2) + rate * m2
    new_std = jnp.sqrt(jnp.maximum(second - new_mean**2, 1e-8))
    weights = (1 - rate) * jax.nn.softmax(model.prior_logits) + rate * share
    # A component no window used this batch keeps its place.
    seen = total > 1e-9
    new_mean = jnp.where(seen[:, None], new_mean, old_mean)
    new_std = jnp.where(seen[:, None], new_std, old_std)
    return eqx.tree_at(
        lambda m: (m.prior_logits, m.prior_means, m.prior_log_stds),
        model,
        (jnp.log(weights), new_mean, jnp.log(new_std)),
    )


def gaussian_kl(
    mean: Float[Array, " L"],
    std: Float[Array, " L"],
    prior_mean: Float[Array, " L"] | float = 0.0,
    prior_std: Float[Array, " L"] | float = 1.0,
) -> Float[Array, ""]:
    """`KL(N(mean, diag(std^2)) || N(prior_mean, diag(prior_std^2)))` =
    `0.5 sum((std^2 + (mean - prior_mean)^2) / prior_std^2 - 1 - 2 log(std / prior_std))`
    (`N(0, I)` by default: `0.5 sum(std^2 + mean^2 - 1 - 2 log std)`)."""
    ratio = std / prior_std
    return 0.5 * jnp.sum(
        ratio**2 + ((mean - prior_mean) / prior_std) ** 2 - 1.0 - 2.0 * jnp.log(ratio)
    )
