"""A belief from trajectories and camera frames, which works with either one missing.

`MultiModalVAE` keeps the trajectory model's decoder, latent prior and normaliser
(`base`, a `StructuredVAE` whose latent is the box map of the goal) and adds an image
path to its posterior `q(c, z | y?, f?)` (a mixture as `StructuredVAE.encode`), in one
of two ways (`fusion`):

- `"product"` (default): a product of experts over the discrete latent. The frame's
  expert `CueExpert` is a classifier `q(c | f)` of the intent component from the
  features; the posterior is `q(c | y) q(c | f) / p(c)` over components, and within a
  component the trajectory model's `q(z | c, y)` (the prior's `p(z | c)` without a
  window). Exact if the frame tells the intent and nothing more of the goal than the
  window does; the trajectory path keeps its NPE encoder trained on plentiful simulated
  episodes, and the expert is a small classifier trained on real frames.
- `"joint"`: one fused network `FusedEncoder` over a tower per modality and presence
  flags, trained with modality sub-sampling on real windows. It can learn anything the
  frame says (and that it overlaps with the window: a product of a frame expert over
  the goal itself would count the cars' positions, which both show, twice), but it is
  fitted on the real episodes only, whose windows are near-copies of each other: it
  learns to recognise an episode and recall its goal, so its held-out loss rises after
  a few hundred steps (toy line: best at step 250 of 1500, then worse), and early
  stopping leaves it less sharp than the product. Kept for frames that carry more than
  the intent.

Training is on real data: the targets are the episodes' goals estimated from their
closed-loop replays (`fit_episodes`, accurate to about 0.005 against posterior widths of
0.02), so no image has to be simulated, and the frames' looks (which colour or vehicle
type goes with which intent) are learned from the data.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax
from jaxtyping import Array, Float, Int, PRNGKeyArray

from ._model import MLP, StructuredVAE

MODALITIES = ("trajectory", "image")
FUSIONS = ("product", "joint")
# Per training example: both modalities, the trajectory only, the frame only.
SUBSETS = ((True, True), (True, False), (False, True))


class FusedEncoder(eqx.Module):
    """`q(c, z | y?, f?)`: towers `trajectory` `(k,) -> (H,)` and `image` `(F,) -> (H,)`
    (ReLU MLPs, ReLU on their outputs), and `fusion` `(2 H + 2,) -> (K (2 L + 1),)` over
    the towers' outputs (zero for a missing modality) and the two presence flags.
    `feature_mean`, `feature_std` `(F,)` z-normalise the visual features."""

    trajectory: MLP
    image: MLP
    fusion: MLP
    feature_mean: Float[Array, " F"]
    feature_std: Float[Array, " F"]

    def __call__(
        self,
        y: Float[Array, " k"],
        f: Float[Array, " F"],
        has_y: Array,
        has_f: Array,
    ) -> Float[Array, " out"]:
        """The raw output for a normalised window `y` and raw features `f`; a modality
        whose flag is off is ignored (its input may hold anything finite)."""
        h_y = jax.nn.relu(self.trajectory(y)) * has_y
        h_f = jax.nn.relu(self.image((f - self.feature_mean) / self.feature_std)) * has_f
        flags = jnp.stack([has_y, has_f]).astype(y.dtype)
        return self.fusion(jnp.concatenate([h_y, h_f, flags]))


class CueExpert(eqx.Module):
    """The frame's expert of the `"product"` fusion: `log q(c | f)` `(K,)` from raw
    features `f` `(F,)` (a ReLU MLP on z-normalised features, then a log-softmax)."""

    classifier: MLP
    feature_mean: Float[Array, " F"]
    feature_std: Float[Array, " F"]
    log_label_prior: Float[Array, " K"]

    def __call__(self, f: Float[Array, " F"]) -> Float[Array, " K"]:
        return jax.nn.log_softmax(self.classifier((f - self.feature_mean) / self.feature_std))

    def likelihood_ratio(self, f: Float[Array, " F"]) -> Float[Array, " K"]:
        """`log q(c | f) - log pi(c)`, with `pi` the frequencies of the components in the
        examples the classifier was fitted on: what the frame adds to a posterior over
        `c` (exact for a calibrated classifier, whatever the prior's weights are)."""
        return self(f) - self.log_label_prior


class MultiModalVAE(eqx.Module):
    """A structured VAE whose posterior reads a window, a frame's features, or both
    (module docstring). `encode` and `sample_posterior` take `observation` (the raw
    window, `(k,)`) and `features` (`(F,)`), each optional; the prior, the decoder and
    the rest are `base`'s. Acts on one example; `jax.vmap` for batches."""

    base: StructuredVAE
    encoder: FusedEncoder | CueExpert
    backbone: str = eqx.field(static=True)
    frames: tuple = eqx.field(static=True)

    def __init__(
        self,
        base: StructuredVAE,
        feature_mean: Float[Array, " F"],
        feature_std: Float[Array, " F"],
        *,
        fusion: str = "product",
        widths: tuple[int, ...] = (512,),
        tower: int = 256,
        backbone: str = "unknown",
        frames: dict | None = None,
        key: PRNGKeyArray,
    ):
        """`base`: the trajectory model (its prior, decoder and, for `"product"`, its
        encoder are kept); the features' normaliser `(F,)`; `fusion` (module docstring);
        `widths` the hidden widths of the expert, or of each tower and the fusion network,
        and `tower` the towers' output size (`"joint"`); `backbone` the name of the
        features' backbone (`inverse_games.perception.backbone`) and `frames` the settings
        of the frames it saw (a dataset manifest's `"frames"` entry without its files:
        size, nuisance, cue), both for the planners' camera (`frame_settings`)."""
        if fusion not in FUSIONS:
            raise ValueError(f"MultiModalVAE: fusion must be one of {FUSIONS}, got {fusion!r}")
        feature_mean, feature_std = jnp.asarray(feature_mean), jnp.asarray(feature_std)
        if feature_mean.ndim != 1 or feature_mean.shape != feature_std.shape:
            raise ValueError(
                f"MultiModalVAE: feature_mean {feature_mean.shape} and feature_std "
                f"{feature_std.shape} must be equal 1-D shapes"
            )
        k_y, k_f, k_u = jax.random.split(key, 3)
        n_c, n_l = base.components, base.latent_dim
        dtype = base.obs_mean.dtype
        mean, std = feature_mean.astype(dtype), feature_std.astype(dtype)
        self.base = base
        self.backbone = backbone
        self.frames = _freeze(frames or {})
        if fusion == "product":
            self.encoder = CueExpert(
                MLP(mean.shape[0], n_c, widths, key=k_f), mean, std, base.prior_log_weights
            )
            return
        out = n_c * 2 * n_l + (n_c if n_c > 1 else 0)
        self.encoder = FusedEncoder(
            trajectory=MLP(base.obs_dim, tower, widths, key=k_y),
            image=MLP(mean.shape[0], tower, widths, key=k_f),
            fusion=MLP(2 * tower + 2, out, widths, key=k_u),
            feature_mean=mean,
            feature_std=std,
        )

    @property
    def frame_settings(self) -> dict:
        """The settings of the frames the image path was fitted on (`{}` if unknown)."""
        return _thaw(self.frames)

    @property
    def fusion(self) -> str:
        return "product" if isinstance(self.encoder, CueExpert) else "joint"

    @property
    def obs_dim(self) -> int:
        return self.base.obs_dim

    @property
    def feature_dim(self) -> int:
        return self.encoder.feature_mean.shape[0]

    def __getattr__(self, name):
        # Everything the trajectory model knows (prior, decoder, box, noise) is `base`'s.
        if name in ("base", "encoder", "backbone", "frames"):
            raise AttributeError(name)
        return getattr(self.base, name)

    def _inputs(self, observation, features):
        dtype = self.base.obs_mean.dtype
        if observation is None and features is None:
            raise ValueError("MultiModalVAE: give an observation window, features, or both")
        if observation is None:
            y, has_y = jnp.zeros((self.obs_dim,), dtype), jnp.zeros((), dtype)
        else:
            y = jnp.asarray(observation, dtype)
            if y.shape != (self.obs_dim,):
                raise ValueError(
                    f"MultiModalVAE: observation has shape {y.shape}, the model reads windows "
                    f"of ({self.obs_dim},)"
                )
            y, has_y = self.base.normalise(y), jnp.ones((), dtype)
        if features is None:
            f, has_f = self.encoder.feature_mean, jnp.zeros((), dtype)
        else:
            f = jnp.asarray(features, dtype)
            if f.shape != (self.feature_dim,):
                raise ValueError(
                    f"MultiModalVAE: features have shape {f.shape}, the model reads "
                    f"({self.feature_dim},) (the backbone it was trained with)"
                )
            has_f = jnp.ones((), dtype)
        return y, f, has_y, has_f

    def _split(self, out):
        return self.base.split(out)

    def encode(
        self,
        observation: Float[Array, " k"] | None = None,
        features: Float[Array, " F"] | None = None,
    ) -> tuple[Float[Array, " K"], Float[Array, "K L"], Float[Array, "K L"]]:
        """`q(c, z | y?, f?)`: log component probabilities `(K,)` and per component the
        Gaussian's mean and standard deviation `(K, L)`, as `StructuredVAE.encode`."""
        y, f, has_y, has_f = self._inputs(observation, features)
        if self.fusion == "joint":
            return self._split(self.encoder(y, f, has_y, has_f))
        base = self.base
        if observation is None:
            log_w = base.prior_log_weights
            means, stds = base.prior_gaussians
        else:
            log_w, means, stds = base.encode(observation)
        if features is not None:  # q(c | y) q(c | f) / p(c), renormalised
            log_w = jax.nn.log_softmax(log_w + self.encoder.likelihood_ratio(f))
        return log_w, means, stds

    def encode_masked(self, y_norm, f, has_y, has_f):
        """`encode` on normalised windows with explicit presence flags (training)."""
        return self._split(self.encoder(y_norm, f, has_y, has_f))

    def sample_posterior(
        self,
        observation: Float[Array, " k"] | None,
        n: int,
        *,
        key: PRNGKeyArray,
        features: Float[Array, " F"] | None = None,
    ) -> Float[Array, "n d"]:
        """`n` samples of the hidden parameters given a window, a frame's features, or
        both (the encoder once, the decoder `n` times, no game solve)."""
        return self.base._sample(*self.encode(observation, features), n, key)

    def sample_prior(self, n: int, *, key: PRNGKeyArray) -> Float[Array, "n d"]:
        return self.base.sample_prior(n, key=key)

    def astype(self, dtype) -> MultiModalVAE:
        return jax.tree_util.tree_map(
            lambda x: x.astype(dtype) if eqx.is_inexact_array(x) else x, self
        )


def _freeze(value):
    """A hashable copy of JSON-like settings (dicts as sorted item tuples, lists as
    tuples), for a static field."""
    if isinstance(value, dict):
        return ("__dict__", tuple((k, _freeze(v)) for k, v in sorted(value.items())))
    if isinstance(value, list | tuple):
        return tuple(_freeze(v) for v in value)
    return value


def _thaw(value):
    if isinstance(value, tuple) and len(value) == 2 and value[0] == "__dict__":
        return {k: _thaw(v) for k, v in value[1]}
    if isinstance(value, tuple):
        return [_thaw(v) for v in value]
    return value


def _log_q(model: MultiModalVAE, y, f, has_y, has_f, c, z):
    log_w, means, stds = model.encode_masked(y, f, has_y, has_f)
    m, s = means[c], stds[c]
    return log_w[c] + jnp.sum(-0.5 * ((z - m) / s) ** 2 - jnp.log(s) - 0.5 * jnp.log(2 * jnp.pi))


def _loss(encoder, model, y, f, has_y, has_f, c, z):
    if isinstance(encoder, CueExpert):  # the classifier's cross-entropy: -log q(c | f)
        log_q = jax.vmap(encoder)(f)
        return -jnp.mean(jnp.take_along_axis(log_q, c[:, None], axis=1))
    model = eqx.tree_at(lambda m: m.encoder, model, encoder)
    log_q = jax.vmap(_log_q, in_axes=(None, 0, 0, 0, 0, 0, 0))(model, y, f, has_y, has_f, c, z)
    return -jnp.mean(log_q)


@eqx.filter_jit
def _step(encoder, opt_state, model, y, f, has_y, has_f, c, z, optimizer):
    loss, grads = eqx.filter_value_and_grad(_loss)(encoder, model, y, f, has_y, has_f, c, z)
    updates, opt_state = optimizer.update(grads, opt_state, eqx.filter(encoder, eqx.is_array))
    return eqx.apply_updates(encoder, updates), opt_state, loss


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
) -> tuple[MultiModalVAE, Float[np.ndarray, " steps"], list[float]]:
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
    is a confident wrong posterior. Returns the model, the losses `-mean log q` per
    step, and the validation losses as `(step, loss)` pairs (empty without
    `validation`); a non-finite validation loss raises `FloatingPointError`."""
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
    schedule = optax.cosine_decay_schedule(float(learning_rate), int(steps), alpha=0.05)
    optimizer = optax.chain(optax.clip_by_global_norm(10.0), optax.adam(schedule))
    opt_state = optimizer.init(eqx.filter(encoder, eqx.is_array))
    rng = np.random.default_rng(int(jax.random.randint(key, (), 0, 2**31 - 1)))
    size = min(batch_size, n)
    losses, val_losses = [], []
    best = (np.inf, encoder, 0)
    if validation is not None:
        val = _validation_batch(model, validation, dtype)

    def check(step):
        v = float(_loss(encoder, model, *val))
        if not np.isfinite(v):
            raise FloatingPointError(
                f"fit_multimodal: the held-out loss is {v} at step {step} (the fit diverged; "
                "lower the learning rate)"
            )
        val_losses.append((step, v))
        return (v, encoder, step) if v < best[0] else best

    for step in range(int(steps)):
        if validation is not None and step % check_every == 0:
            best = check(step)
        idx = rng.choice(n, size, replace=False)
        has_y, has_f = subset_flags(size, rng, dtype)
        has_y, has_f = _without_windows(windowless[idx], has_y, has_f)
        encoder, opt_state, loss = _step(
            encoder, opt_state, model, jnp.asarray(y_norm[idx]), jnp.asarray(f[idx], dtype),
            jnp.asarray(has_y), jnp.asarray(has_f), jnp.asarray(c[idx]),
            jnp.asarray(z[idx], dtype), optimizer,
        )  # fmt: skip
        losses.append(loss)
    if validation is not None:
        best = check(int(steps))
        encoder = best[1]
    fitted = eqx.tree_at(lambda m: m.encoder, model, encoder)
    return fitted, np.asarray(jnp.stack(losses)), val_losses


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


def multimodal_template(base, entry: dict) -> MultiModalVAE:
    """A `MultiModalVAE` of a run's architecture (values to be overwritten by a load)."""
    config = entry["config"]
    dim = int(entry["feature_dim"])
    dtype = base.obs_mean.dtype
    return MultiModalVAE(
        base, jnp.zeros((dim,), dtype), jnp.ones((dim,), dtype),
        fusion=config.get("fusion", "product"), widths=tuple(config["widths"]),
        tower=int(config["tower"]), backbone=str(entry["backbone"]),
        frames=entry.get("frames"), key=jax.random.PRNGKey(0),
    )  # fmt: skip
