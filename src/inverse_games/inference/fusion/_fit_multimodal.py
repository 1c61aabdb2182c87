"""Fitting the image path of a `MultiModalVAE` (`fit_multimodal`): the product's frame
expert by cross-entropy, or the joint encoder by maximum likelihood of the examples'
`(c, z)` with modality sub-sampling."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int, PRNGKeyArray

from ..belief._model import mixture_log_density
from ..belief._multimodal import SUBSETS, CueExpert, MultiModalVAE
from ..training._fit import FitResult, minibatch_fit


def _log_q(model: MultiModalVAE, y, f, has_y, has_f, c, z):
    return mixture_log_density(*model.encode_masked(y, f, has_y, has_f), c, z)


def _loss(encoder, model, y, f, has_y, has_f, c, z):
    if isinstance(encoder, CueExpert):  # the classifier's cross-entropy: -log q(c | f)
        log_q = jax.vmap(encoder)(f)
        return -jnp.mean(jnp.take_along_axis(log_q, c[:, None], axis=1))
    model = eqx.tree_at(lambda m: m.encoder, model, encoder)
    log_q = jax.vmap(_log_q, in_axes=(None, 0, 0, 0, 0, 0, 0))(model, y, f, has_y, has_f, c, z)
    return -jnp.mean(log_q)


def subset_flags(n: int, rng: np.random.Generator, dtype) -> tuple[np.ndarray, np.ndarray]:
    """Presence flags `(n,)` of each modality for `n` examples: both present for half,
    the trajectory only and the frame only for a quarter each (`SUBSETS`)."""
    pick = rng.choice(3, size=n, p=(0.5, 0.25, 0.25))
    flags = np.asarray(SUBSETS, dtype)[pick]
    return flags[:, 0], flags[:, 1]


def fit_multimodal(
    model: MultiModalVAE,
    observations: Float[Array, "N k"],
    features: Float[Array, "N F"],
    components: Int[Array, " N"],
    latents: Float[Array, "N L"],
    *,
    key: PRNGKeyArray,
    steps: int = 6000,
    batch_size: int = 256,
    learning_rate: float = 1e-3,
    validation: tuple | None = None,
    check_every: int = 250,
    patience: int | None = None,
    progress: bool = False,
) -> FitResult[MultiModalVAE]:
    """The image path fitted to the examples: for `"product"`, the expert's
    cross-entropy `-log q(c | f)` (the windows and latents are not used); for `"joint"`,
    the fused encoder by maximum likelihood of the examples' `(c, z)` under
    `q(c, z | subset)`, each example's modalities sub-sampled afresh every step
    (`subset_flags`). Adam with a cosine decay to 5%.

    An example whose observation row is all NaN has no window: a frame seen before the
    first full window (the opponent has just appeared). It enters the frame-only subset
    only. Why: windows end at step `T` or later, so without such examples the image path
    never sees the first frames of an episode, where the opponent is at the edge of the
    view, and that is where a frame alone must give the belief.

    `validation`: `(observations, features, components, latents)` of held-out examples
    (other episodes). Every `check_every` steps their loss is measured, with every
    modality subset equally, and the encoder of the lowest one is returned (early
    stopping). Why: the frames of one episode are all alike, so a network can learn to
    recognise an episode from its frame noise and recall its goal; on new episodes that
    is a confident wrong posterior. The result (`FitResult`) holds the model, the losses
    `-mean log q` per step, and the validation losses as `(step, loss)` pairs (empty
    without `validation`); a non-finite validation loss raises `FloatingPointError`. `patience`:
    the fit stops that many steps after the lowest validation loss (`EarlyStopping`;
    `None`: all `steps`). `progress`: a progress bar with the last held-out loss."""
    y = np.asarray(observations)
    f, c, z = np.asarray(features), np.asarray(components), np.asarray(latents)
    n = len(y)
    if not (len(f) == len(c) == len(z) == n > 0):
        raise ValueError(
            f"fit_multimodal: observations {y.shape}, features {f.shape}, components "
            f"{c.shape} and latents {z.shape} must share a leading size > 0"
        )
    if y.shape[1:] != (model.obs_dim,) or f.shape[1:] != (model.feature_dim,):
        raise ValueError(
            f"fit_multimodal: windows ({model.obs_dim},) and features ({model.feature_dim},) "
            f"per example, got {y.shape[1:]} and {f.shape[1:]}"
        )
    n_c, n_l = model.base.components, model.base.latent_dim
    if z.shape[1:] != (n_l,) or c.ndim != 1 or not np.all((c >= 0) & (c < n_c)):
        raise ValueError(
            f"fit_multimodal: latents ({n_l},) per example and components in 0..{n_c - 1}, "
            f"got latents {z.shape[1:]} and components in {c.min()}..{c.max()}"
        )
    if validation is not None and not len(validation[0]):
        raise ValueError("fit_multimodal: the validation set is empty")
    windowless = _windowless(y, "observations")
    dtype = model.base.obs_mean.dtype
    y_norm = np.asarray(jax.vmap(model.base.normalise)(jnp.asarray(np.nan_to_num(y), dtype)))
    encoder = model.encoder
    if isinstance(encoder, CueExpert):  # the frequencies the classifier will learn
        counts = np.bincount(c, minlength=n_c) + 0.5
        prior = jnp.asarray(np.log(counts / counts.sum()), dtype)
        encoder = eqx.tree_at(lambda e: e.log_label_prior, encoder, prior)
    size = min(batch_size, n)

    def sample(rng):
        idx = rng.choice(n, size, replace=False)
        has_y, has_f = subset_flags(size, rng, dtype)
        has_y, has_f = _without_windows(windowless[idx], has_y, has_f)
        return (
            model, jnp.asarray(y_norm[idx]), jnp.asarray(f[idx], dtype), jnp.asarray(has_y),
            jnp.asarray(has_f), jnp.asarray(c[idx]), jnp.asarray(z[idx], dtype),
        )  # fmt: skip

    held_out = None
    if validation is not None:
        val = _validation_batch(model, validation, dtype)
        held_out = lambda e: _loss(e, model, *val)  # noqa: E731
    fit = minibatch_fit(
        _loss, encoder, sample, key=key, steps=steps, learning_rate=learning_rate,
        name="fit_multimodal", validation=held_out, check_every=check_every,
        patience=patience, progress=progress, desc="image path",
    )  # fmt: skip
    fitted = eqx.tree_at(lambda m: m.encoder, model, fit.model)
    return FitResult(fitted, fit.losses, fit.validation)


def _windowless(y: np.ndarray, name: str) -> np.ndarray:
    """`(N,)` rows of `y` that are all NaN (no window); a partly NaN row is refused."""
    nan = np.isnan(y)
    bad = nan.any(axis=1) & ~nan.all(axis=1) | np.isinf(y).any(axis=1)
    if bad.any():
        raise ValueError(
            f"fit_multimodal: {name} row {int(np.argmax(bad))} is partly NaN or infinite "
            "(a row of NaN is an example without a window; others must be finite)"
        )
    return nan.all(axis=1)


def _without_windows(windowless, has_y, has_f):
    """A windowless example is shown as a frame alone."""
    has_y = np.where(windowless, 0, has_y).astype(has_y.dtype)
    has_f = np.where(windowless, 1, has_f).astype(has_f.dtype)
    return has_y, has_f


def _validation_batch(model, validation, dtype):
    """Held-out examples, each once per modality subset (`SUBSETS`; a windowless one as a
    frame alone every time)."""
    y, f, c, z = (np.asarray(a) for a in validation)
    windowless = np.tile(_windowless(y, "validation observations"), len(SUBSETS))
    y = np.asarray(jax.vmap(model.base.normalise)(jnp.asarray(np.nan_to_num(y), dtype)))
    flags = np.asarray(SUBSETS, dtype)
    has_y, has_f = _without_windows(
        windowless, np.repeat(flags[:, 0], len(y)), np.repeat(flags[:, 1], len(y))
    )
    rep = len(SUBSETS)
    return (
        jnp.asarray(np.tile(y, (rep, 1))), jnp.asarray(np.tile(f, (rep, 1)), dtype),
        jnp.asarray(has_y), jnp.asarray(has_f),
        jnp.asarray(np.tile(c, rep)), jnp.asarray(np.tile(z, (rep, 1)), dtype),
    )  # fmt: skip
