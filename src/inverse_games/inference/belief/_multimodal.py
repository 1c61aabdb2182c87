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

Beside the encoder, an optional image decoder `p(f | c, z)` (`image_decoder`, a
`FeatureDecoder`): the Gaussian likelihood of a frame's features under the generative
model, for the evidence of a frame and the intent by Bayes' rule
(`feature_log_likelihood`, `frame_log_evidence`, `frame_log_posterior`).

Training is on real data: the targets are the episodes' goals estimated from their
closed-loop replays (`fit_episodes`, accurate to about 0.005 against posterior widths of
0.02), so no image has to be simulated, and the frames' looks (which colour or vehicle
type goes with which intent) are learned from the data.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, Int, PRNGKeyArray

from ._feature_decoder import FeatureDecoder
from ._model import MLP, StructuredVAE
from ._pixel_cnn import PixelCNN

FUSIONS = ("product", "joint")
EXPERTS = ("mlp", "cnn")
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
    features `f` `(F,)` (a ReLU MLP on z-normalised features, then a log-softmax). With a
    `cnn` (`PixelCNN`, features that are raw pixels) the MLP reads the CNN's output, and
    both are trained together (end to end from the pixels)."""

    classifier: MLP
    feature_mean: Float[Array, " F"]
    feature_std: Float[Array, " F"]
    log_label_prior: Float[Array, " K"]
    cnn: PixelCNN | None = None

    def __call__(self, f: Float[Array, " F"]) -> Float[Array, " K"]:
        x = (f - self.feature_mean) / self.feature_std
        if self.cnn is not None:
            x = self.cnn(x)
        return jax.nn.log_softmax(self.classifier(x))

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
    image_decoder: FeatureDecoder | None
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
        decoder_widths: tuple[int, ...] | None = None,
        expert: str = "mlp",
        key: PRNGKeyArray,
    ):
        """`base`: the trajectory model (its prior, decoder and, for `"product"`, its
        encoder are kept); the features' normaliser `(F,)`; `fusion` (module docstring);
        `widths` the hidden widths of the expert, or of each tower and the fusion network,
        and `tower` the towers' output size (`"joint"`); `backbone` the name of the
        features' backbone (`inverse_games.perception.backbone`) and `frames` the settings
        of the frames it saw (a dataset manifest's `"frames"` entry without its files:
        size, nuisance, cue), both for the planners' camera (`frame_settings`);
        `decoder_widths` the hidden widths of the image decoder `p(f | c, z)`
        (`FeatureDecoder`; `None`: no image decoder); `expert` the frame expert's network
        (`"product"` only): `"mlp"` on the features, or `"cnn"`, a `PixelCNN` in front of
        it, for features that are raw pixels (`perception.RawPixels`)."""
        if fusion not in FUSIONS:
            raise ValueError(f"MultiModalVAE: fusion must be one of {FUSIONS}, got {fusion!r}")
        check_expert("MultiModalVAE", expert, fusion)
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
        self.image_decoder = None
        if decoder_widths is not None:
            self.image_decoder = FeatureDecoder(
                n_c, n_l, mean, std, widths=tuple(decoder_widths), key=jax.random.fold_in(key, 7)
            )
        if fusion == "product":
            cnn, n_in = None, mean.shape[0]
            if expert == "cnn":
                from ...perception import image_side

                cnn = PixelCNN(image_side(n_in), key=k_y)
                n_in = cnn.out_dim
            self.encoder = CueExpert(
                MLP(n_in, n_c, widths, key=k_f), mean, std, base.prior_log_weights, cnn=cnn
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
        if name in ("base", "encoder", "image_decoder", "backbone", "frames"):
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
            f, has_f = self._features(features), jnp.ones((), dtype)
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

    def _image_decoder(self) -> FeatureDecoder:
        if self.image_decoder is None:
            raise ValueError(
                "MultiModalVAE: this model has no image decoder (fit one with "
                "FusionConfig(decoder_widths=...), the default of train_multimodal)"
            )
        return self.image_decoder

    def _features(self, features):
        f = jnp.asarray(features, self.base.obs_mean.dtype)
        if f.shape != (self.feature_dim,):
            raise ValueError(
                f"MultiModalVAE: features have shape {f.shape}, the model reads "
                f"({self.feature_dim},) (the backbone it was trained with)"
            )
        return f

    def feature_log_likelihood(
        self, features: Float[Array, " F"], c: Int[Array, ""], z: Float[Array, " L"]
    ) -> Float[Array, ""]:
        """The image decoder's `log p(f | c, z)` (nats) of a frame's features `(F,)` for
        component `c` and latent `z` `(L,)` (`FeatureDecoder`)."""
        return self._image_decoder().log_likelihood(self._features(features), c, z)

    def frame_log_evidence(
        self, features: Float[Array, " F"], *, key: PRNGKeyArray, n: int = 256
    ) -> Float[Array, " K"]:
        """`log p(f | c)` per component `(K,)` (nats): the image decoder's likelihood
        averaged over `n` draws of the prior's `p(z | c)` (a log-mean-exp). Low for every
        component: a frame unlike those the model was fitted on."""
        means, stds = self.base.prior_gaussians
        return self._image_decoder().log_evidence(
            self._features(features), means, stds, key=key, n=n
        )

    def frame_log_posterior(
        self, features: Float[Array, " F"], *, key: PRNGKeyArray, n: int = 256
    ) -> Float[Array, " K"]:
        """`log p(c | f)` `(K,)` by Bayes' rule over the generative model: the prior's
        weights times `frame_log_evidence`, normalised. The encoder's frame expert is a
        classifier of the same; this route needs no classifier."""
        log_e = self.frame_log_evidence(features, key=key, n=n)
        return jax.nn.log_softmax(self.base.prior_log_weights + log_e)

    def astype(self, dtype) -> MultiModalVAE:
        return jax.tree_util.tree_map(
            lambda x: x.astype(dtype) if eqx.is_inexact_array(x) else x, self
        )


def check_expert(owner: str, expert: str, fusion: str) -> None:
    """Refuse an unknown frame expert, or the CNN with a fusion other than the product."""
    if expert not in EXPERTS or (expert == "cnn" and fusion != "product"):
        raise ValueError(
            f"{owner}: expert must be one of {EXPERTS} ('cnn' with the product fusion "
            f"only), got {expert!r} with fusion {fusion!r}"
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


def multimodal_template(base, entry: dict) -> MultiModalVAE:
    """A `MultiModalVAE` of a run's architecture (values to be overwritten by a load)."""
    config = entry["config"]
    dim = int(entry["feature_dim"])
    dtype = base.obs_mean.dtype
    return MultiModalVAE(
        base, jnp.zeros((dim,), dtype), jnp.ones((dim,), dtype),
        fusion=config.get("fusion", "product"), widths=tuple(config["widths"]),
        tower=int(config["tower"]), backbone=str(entry["backbone"]),
        frames=entry.get("frames"), decoder_widths=_decoder_widths(entry),
        expert=config.get("expert", "mlp"), key=jax.random.PRNGKey(0),
    )  # fmt: skip


def _decoder_widths(entry: dict) -> tuple[int, ...] | None:
    """The image decoder's widths of a run's `"multimodal"` entry (`None`: none kept)."""
    decoder = entry.get("image_decoder")
    return None if decoder is None else tuple(int(w) for w in decoder["widths"])
