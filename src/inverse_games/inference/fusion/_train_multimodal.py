"""Adding the image modality to a trained run (`train --modalities image,trajectory`).

The run must have been trained by episodes (`[train] method = "episodes"`): its
`episodes.npz` holds every training episode's goal estimated from its closed-loop replay,
which are the targets of the fused encoder (`MultiModalVAE`, `fit_multimodal`). The
prior and decoder stay the trajectory model's. A tenth of the fitted training episodes is
held out for early stopping; the validation episodes of the dataset, and the true goals,
are not used.

The run folder then holds `model-multimodal.eqx`, and `run.json` a `"multimodal"` entry
(the backbone, sizes, losses, and the trajectory model it extends); `load_run` returns
the `MultiModalVAE`.
"""

from __future__ import annotations

import time
from pathlib import Path

import equinox as eqx
import jax
import numpy as np

from ...data import Dataset
from ..belief._checkpoint import RunError, read_run, write_leaves, write_run
from ..belief._data import dataset_fingerprint
from ..belief._feature_decoder import LOG_2PI
from ..belief._multimodal import FUSIONS, MultiModalVAE, check_expert
from ..training._result import TrainResult
from ._fit_feature_decoder import fit_feature_decoder
from ._fit_multimodal import fit_multimodal

MULTIMODAL_FILE = "model-multimodal.eqx"


class FusionConfig(eqx.Module):
    """Settings of the fused encoder and its fit: hidden `widths` of each tower and of
    the fusion network (the paper's encoder width, 512), the towers' output size
    `tower`, Adam `steps`, `batch_size`, `learning_rate`, the fraction of fitted training
    episodes held out for early stopping, and the `seed`. `early_frames`: the frames
    before each episode's first full window join the fit as frame-only examples (the
    opponent has just appeared; without them the image path never sees those frames).
    `decoder_widths`: the hidden widths of the image decoder `p(f | c, z)`
    (`FeatureDecoder`, fitted `decoder_steps` Adam steps on the same examples, with the
    same held-out episodes); `None` fits none. `expert`: the frame expert's network of
    the product fusion, `"mlp"` on the features or `"cnn"` (`PixelCNN`) trained end to
    end on raw pixels (a `RawPixels` backbone, such as `pixels@24+crop24`). `patience`:
    both fits stop that many steps after their lowest held-out loss (`None`: all steps;
    the network of the lowest is kept either way)."""

    fusion: str = eqx.field(default="product", static=True)
    widths: tuple[int, ...] = eqx.field(default=(512,), static=True)
    tower: int = eqx.field(default=256, static=True)
    steps: int = eqx.field(default=6000, static=True)
    batch_size: int = eqx.field(default=256, static=True)
    learning_rate: float = eqx.field(default=1e-3, static=True)
    held_out: float = eqx.field(default=0.1, static=True)
    seed: int = eqx.field(default=0, static=True)
    early_frames: bool = eqx.field(default=True, static=True)
    decoder_widths: tuple[int, ...] | None = eqx.field(default=(256,), static=True)
    decoder_steps: int = eqx.field(default=3000, static=True)
    expert: str = eqx.field(default="mlp", static=True)
    patience: int | None = eqx.field(default=None, static=True)

    def __check_init__(self):
        if self.fusion not in FUSIONS:
            raise ValueError(f"FusionConfig: fusion must be one of {FUSIONS}, got {self.fusion!r}")
        check_expert("FusionConfig", self.expert, self.fusion)
        if not (self.widths and all(isinstance(w, int) and w >= 1 for w in self.widths)):
            raise ValueError(f"FusionConfig: widths must be positive integers, got {self.widths}")
        widths = self.decoder_widths
        if widths is not None and not (
            isinstance(widths, tuple)
            and widths
            and all(isinstance(w, int) and w >= 1 for w in widths)
        ):
            raise ValueError(
                f"FusionConfig: decoder_widths must be a tuple of positive integers or None, "
                f"got {widths!r}"
            )
        p = self.patience
        if p is not None and not (isinstance(p, int) and not isinstance(p, bool) and p >= 1):
            raise ValueError(f"FusionConfig: patience must be an integer >= 1 or None, got {p!r}")
        for name in ("tower", "steps", "batch_size", "decoder_steps"):
            value = getattr(self, name)
            if not (isinstance(value, int) and value >= 1):
                raise ValueError(f"FusionConfig: {name} must be an integer >= 1, got {value!r}")
        if not self.learning_rate > 0:
            raise ValueError(f"FusionConfig: learning_rate must be > 0, got {self.learning_rate}")
        if not isinstance(self.early_frames, bool):
            raise ValueError(f"FusionConfig: early_frames must be a bool: {self.early_frames!r}")
        if not 0 < self.held_out < 1:
            raise ValueError(f"FusionConfig: held_out must lie in (0, 1), got {self.held_out}")

    def to_dict(self) -> dict:
        return {
            "fusion": self.fusion, "widths": list(self.widths), "tower": self.tower,
            "steps": self.steps,
            "batch_size": self.batch_size, "learning_rate": self.learning_rate,
            "held_out": self.held_out, "seed": self.seed, "early_frames": self.early_frames,
            "decoder_widths": None if self.decoder_widths is None else list(self.decoder_widths),
            "decoder_steps": self.decoder_steps, "expert": self.expert,
            "patience": self.patience,
        }  # fmt: skip


def latent_targets(model, goals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """`(c, z)` of goals `(N, d)` under a box-map model: `z` the inverse box map, `c` the
    prior component of highest weighted density at `z`."""
    lo, hi = np.asarray(model.lower), np.asarray(model.upper)
    z = 2.0 * (np.asarray(goals) - lo) / (hi - lo) - 1.0
    means, stds = (np.asarray(a) for a in model.prior_gaussians)
    log_w = np.asarray(model.prior_log_weights)
    logp = log_w - np.sum(0.5 * ((z[:, None] - means) / stds) ** 2 + np.log(stds), axis=-1)
    return np.argmax(logp, axis=1), z


def train_multimodal(
    dataset: Dataset,
    run_folder: str | Path,
    *,
    backbone: str,
    config: FusionConfig | None = None,
    progress: bool = True,
) -> TrainResult:
    """Fit the fused encoder of the run in `run_folder` on `dataset`'s training windows
    and their frames' cached `backbone` features (`add_features`); returns the run's
    record (`TrainResult`), whose `multimodal` is `run.json`'s new `"multimodal"` entry
    (module docstring)."""
    from ..belief._run import load_run
    from ..training._train_episodes import EPISODES_FILE

    config = FusionConfig() if config is None else config
    folder = Path(run_folder)
    run = load_run(folder)
    info = read_run(folder)
    if "multimodal" in info:
        base = run.model.base
        trajectory_entry = info["multimodal"]["trajectory_model"]
    else:
        base, trajectory_entry = run.model, info["model"]
    if info.get("dataset") != dataset_fingerprint(dataset):
        raise RunError(
            f"{folder}: the run was trained on another dataset than {dataset.folder}; the "
            "image path is fitted on the run's own data (its episodes' goals)"
        )
    frames = {k: v for k, v in (dataset.manifest.get("frames") or {}).items() if k != "files"}
    path = folder / EPISODES_FILE
    if run.train_config.method != "episodes" or not path.is_file():
        raise RunError(
            f"{folder}: the image modality is added to a run trained by episodes ([train] "
            "method = 'episodes'), whose episodes.npz holds the training episodes' goals"
        )
    with np.load(path, allow_pickle=False) as f:
        episodes, estimates, fitted = f["episodes"], f["estimates"], f["fitted"]
    windows = dataset.windows("train")
    # Every frame's features, read once: a window's are those of its last frame.
    episode_ids = dataset.episodes("train")["episode"]
    per_frame = dataset.episode_features(backbone, "train")  # (n, S + 1, F)
    row_of = {int(e): i for i, e in enumerate(episode_ids)}
    early = int(dataset.manifest["window"])
    rows = np.array([row_of[int(e)] for e in windows["window_episode"]])
    features = per_frame[rows, windows["window_start"] + early]
    goal_of = {int(e): g for e, g, ok in zip(episodes, estimates, fitted, strict=True) if ok}
    keep = np.array([int(e) in goal_of for e in windows["window_episode"]])
    if not keep.any():
        raise RunError(f"{folder}: no training window belongs to a fitted episode")
    ep = windows["window_episode"][keep]
    y, f = windows["observations"][keep], features[keep]
    # The frames before the first full window (the opponent has just appeared) as
    # examples without a window (NaN rows): the image path is asked for them alone.
    if config.early_frames:
        first = per_frame[:, :early]  # (n, T, F)
        mine = np.array([int(e) in goal_of for e in episode_ids])
        ep = np.concatenate([ep, np.repeat(episode_ids[mine], early)])
        f = np.concatenate([f, first[mine].reshape(-1, f.shape[1])])
        y = np.concatenate([y, np.full((int(mine.sum()) * early, y.shape[1]), np.nan)])
    goals = np.stack([goal_of[int(e)] for e in ep])
    c, z = latent_targets(base, goals)
    rng = np.random.default_rng(config.seed)
    ids = np.array(sorted(goal_of))
    held = set(rng.choice(ids, max(1, round(config.held_out * len(ids))), replace=False).tolist())
    val = np.array([int(e) in held for e in ep])
    key = jax.random.PRNGKey(config.seed)
    model = MultiModalVAE(
        base, f[~val].mean(0), f[~val].std(0) + 1e-3, fusion=config.fusion,
        widths=config.widths, tower=config.tower, backbone=backbone, frames=frames,
        decoder_widths=config.decoder_widths, expert=config.expert,
        key=jax.random.fold_in(key, 0),
    )  # fmt: skip
    if progress:
        from tqdm.auto import tqdm

        tqdm.write(
            f"fusion: {int((~val).sum())} windows of {len(ids) - len(held)} episodes, "
            f"{int(val.sum())} of {len(held)} held out; features {f.shape[1]}-D ({backbone})"
        )
    t0 = time.perf_counter()
    fit = fit_multimodal(
        model, y[~val], f[~val], c[~val], z[~val], key=jax.random.fold_in(key, 1),
        steps=config.steps, batch_size=config.batch_size, learning_rate=config.learning_rate,
        validation=(y[val], f[val], c[val], z[val]), patience=config.patience,
        progress=progress,
    )  # fmt: skip
    model, losses, val_losses = fit.model, fit.losses, fit.validation
    decoder = None
    if model.image_decoder is not None:  # the image decoder, on every example with a frame
        decoder_fit = fit_feature_decoder(
            model.image_decoder, f[~val], c[~val], z[~val], key=jax.random.fold_in(key, 2),
            steps=config.decoder_steps, batch_size=config.batch_size,
            learning_rate=config.learning_rate, validation=(f[val], c[val], z[val]),
            patience=config.patience,
        )  # fmt: skip
        model = eqx.tree_at(lambda m: m.image_decoder, model, decoder_fit.model)
        decoder = {
            "widths": list(config.decoder_widths),
            "val_nll_per_feature": min(v for _, v in decoder_fit.validation),
            # A Gaussian per feature that ignores the latent, on the same held-out frames:
            # what the decoder's figure is to be read against.
            "baseline_nll_per_feature": _baseline_nll(f[~val], f[val]),
        }
    entry = {
        "backbone": backbone,
        "feature_dim": int(f.shape[1]),
        "frames": frames,
        "config": config.to_dict(),
        "train_windows": int((~val).sum()),
        "held_out_windows": int(val.sum()),
        "train_loss": float(np.mean(losses[-max(len(losses) // 20, 1) :])),
        "val_losses": [[int(t), float(v)] for t, v in val_losses],
        "best_step": int(fit.best_step),
        "wall_s": time.perf_counter() - t0,
        "trajectory_model": trajectory_entry,
    }
    if decoder is not None:
        entry["image_decoder"] = decoder
    info["multimodal"] = entry
    digest = write_leaves(folder / MULTIMODAL_FILE, model)
    epoch = int(trajectory_entry.get("epoch", 1))
    info["model"] = {"file": MULTIMODAL_FILE, "sha256": digest, "epoch": epoch}
    write_run(folder, info)
    return TrainResult(folder, info)


def _baseline_nll(train: np.ndarray, held_out: np.ndarray) -> float:
    """Mean negative log-likelihood per feature of `held_out` under independent Gaussians
    fitted to `train` (in the normalised units `FeatureDecoder` is scored in)."""
    mean, std = train.mean(0), train.std(0) + 1e-3
    r = (held_out - mean) / std
    return float(np.mean(0.5 * r**2) + 0.5 * LOG_2PI)
