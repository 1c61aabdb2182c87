"""Loading a trained run for inference."""

from __future__ import annotations

import json
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp

from ..data import DatasetError, scenario_from_config
from ..scenarios import AbstractScenario
from ._checkpoint import RunError, read_leaves, read_run
from ._config import TrainConfig, VAEConfig
from ._config_io import config_from_dict
from ._model import StructuredVAE, initial_noise


class TrainedRun:
    """A run folder opened for inference.

    Attributes:
        folder: the run folder.
        info: the contents of `run.json` (configuration, sizes, history, ...).
        scenario: the scenario the model was trained on.
        model: the `StructuredVAE` of the best validation epoch (a `MultiModalVAE` for a
            run with the image modality); `model.sample_posterior` and
            `model.sample_prior` give samples in the scenario's units.
        model_config, train_config: the run's configuration.
    """

    def __init__(self, folder: Path, info: dict, scenario, model, model_config, train_config):
        self.folder = folder
        self.info = info
        self.scenario: AbstractScenario = scenario
        self.model: StructuredVAE = model
        self.model_config: VAEConfig = model_config
        self.train_config: TrainConfig = train_config

    @property
    def history(self) -> list[dict]:
        return self.info["history"]

    @property
    def best_epoch(self) -> int:
        return int(self.info["model"]["epoch"])


def model_template(scenario: AbstractScenario, config: VAEConfig, obs_dim: int) -> StructuredVAE:
    """A model of the right architecture (values to be overwritten by a load)."""
    dtype = jnp.result_type(float)
    return StructuredVAE(
        config,
        jnp.zeros((obs_dim,), dtype),
        jnp.ones((obs_dim,), dtype),
        scenario.hidden_box,
        key=jax.random.PRNGKey(0),
        noise=1.0,
    )


def load_run(folder: str | Path, *, epoch: int | None = None) -> TrainedRun:
    """Open a run folder written by `train`: its best-validation model, or with `epoch`
    the model after that epoch (kept when trained with `TrainConfig.keep_models`).

    Raises `RunError` naming the problem for a missing, corrupt or foreign folder, a model
    file that does not match the run's architecture, or a run that has not finished an
    epoch yet."""
    folder = Path(folder)
    info = read_run(folder)
    try:
        scenario = scenario_from_config(info["scenario"])
    except DatasetError as err:
        raise RunError(f"{folder / 'run.json'}: {err}") from None
    config = upgraded_config(info)
    model_config, train_config = config_from_dict(config, source=str(folder / "run.json"))
    if "model" not in info:
        raise RunError(f"{folder}: no model yet (training has not finished an epoch)")
    like = model_template(scenario, model_config, int(info["sizes"]["obs_dim"]))
    if "multimodal" in info and epoch is not None:
        raise RunError(
            f"{folder}: a run with the image modality keeps one model (its epochs' files "
            "are the trajectory model's); load it without epoch="
        )
    if "multimodal" in info:  # the image path over the trajectory model
        from ._multimodal import multimodal_template

        like = multimodal_template(like, info["multimodal"])
    entry = info["model"]
    if epoch is not None:
        done = {h["epoch"]: h for h in info["history"]}
        if epoch not in done or "model_sha256" not in done[epoch]:
            raise RunError(
                f"{folder}: no model kept for epoch {epoch} (epochs done: {len(done)}; "
                "models of every epoch are kept with [train] keep_models = true)"
            )
        entry = {"file": f"models/model-{epoch:05d}.eqx", "sha256": done[epoch]["model_sha256"]}
    model = _read_model(
        folder / entry["file"], like, entry["sha256"], info["version"], model_config
    )
    return TrainedRun(folder, info, scenario, model, model_config, train_config)


def upgraded_config(info: dict) -> dict:
    """The configuration of a run as this version reads it: a version-1 run (before
    latent mixtures, segmented predictions and the likelihood setting) had one Gaussian
    latent, one open-loop solve per window, and the authors' likelihood unless it set
    `likelihood_noise`; a run without `[train] method` was trained by the ELBO, and one
    without the decoder's keys had the authors' 16-D latent and tanh decoder."""
    config = json.loads(json.dumps(info["config"]))
    # Runs written before the episodes method and the box-map defaults were trained by
    # the ELBO with the authors' sizes and a tanh decoder: keys they lack mean those.
    config.setdefault("train", {}).setdefault("method", "elbo")
    model = config.setdefault("model", {})
    model.setdefault("latent_dim", 16)
    model.setdefault("decoder_widths", [80, 80])
    model.setdefault("decoder_output", "tanh")
    if info.get("version") == 1:
        model = config.setdefault("model", {})
        model.setdefault("components", 1)
        model.setdefault("learned_prior", False)
        model.setdefault("prediction_segment", None)
        noise = model.get("likelihood_noise")
        model.setdefault("likelihood", "authors" if noise is None else "noise")
    return config


def _read_model(
    path: Path, like: StructuredVAE, digest: str, version: int, config
) -> StructuredVAE:
    if version != 1:
        return read_leaves(path, like, digest=digest, what="model")
    # Version 1 stored (encoder, decoder, obs_mean, obs_std, lower, upper); its noise
    # followed from the configuration.
    old = read_leaves(
        path,
        (like.encoder, like.decoder, like.obs_mean, like.obs_std, like.lower, like.upper),
        digest=digest,
        what="model",
    )
    model = eqx.tree_at(
        lambda m: (m.encoder, m.decoder, m.obs_mean, m.obs_std, m.lower, m.upper), like, old
    )
    noise = jnp.asarray(initial_noise(config, 0.0, model.obs_std), model.obs_std.dtype)
    return eqx.tree_at(lambda m: m.log_noise, model, jnp.log(noise))


PRETRAINED = {  # name -> folder in the package
    "intersection": "intersection-episodes",
    "intersection-episodes": "intersection-episodes",
    "intersection-elbo": "intersection",
    "intersection-colour": "intersection-colour",
}


def pretrained(name: str = "intersection") -> TrainedRun:
    """A trained run shipped with the package (model and `run.json` only, no checkpoint).

    `"intersection"` (default; also called `"intersection-episodes"`): the default
    training (`[train] method = "episodes"`, `VAEConfig()` and `TrainConfig()`) on the
    paper's 700-episode intersection dataset (`inverse-games generate --episodes 700
    --seed 0`, default sensor noise 0.01): prior deconvolved from the 517 of 540 training
    episodes whose closed-loop replays fitted, encoder fitted on windows of 1000 episodes
    simulated from it; 56 minutes on 2 cores (shared with other jobs). Its figures are in
    bench/results/vae.json and docs/belief.md: its prior and posterior sit where
    the exact ones do.

    `"intersection-elbo"`: the paper's training (the ELBO through the solver,
    bench/configs/vae_intersection.toml, 24 epochs) on the same dataset; the model of
    epoch 18, where the validation loss reached its plateau (bench/vae.py's rule; 50
    minutes on 2 cores). Right mode mass, but its prior is stretched along the goal
    box's edges (docs/belief.md). Its `run.json` holds the run's history.

    `"intersection-colour"`: a `MultiModalVAE` of the colour variant (`Intersection(cue=
    "colour")`: a blue car turns left, a red one goes straight), the trajectory model
    trained by episodes on 300 episodes with frames (bench/multimodal.py's dataset) and
    the image path on their frames' object-centric features
    (`efficientnet-lite0@96+crop24`), with a compact frame expert and image decoder
    (`FusionConfig(widths=(64,), decoder_widths=(64,))`) so that the package stays small.
    Its camera needs the `vision` extra.
    """
    if name not in PRETRAINED:
        raise ValueError(f"no pretrained run {name!r} (available: {list(PRETRAINED)})")
    from importlib.resources import files

    folder = PRETRAINED[name]
    return load_run(Path(str(files("inverse_games.inference") / "pretrained" / folder)))
