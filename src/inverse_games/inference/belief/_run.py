"""Loading a trained run for inference."""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp

from ...data import DatasetError, scenario_from_config
from ...scenarios import AbstractScenario
from ._checkpoint import RunError, read_leaves, read_run
from ._config import ConfigError, TrainConfig, VAEConfig
from ._config_io import config_from_dict
from ._likelihood import GameObservationModel, observation_model
from ._model import StructuredVAE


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

    def observation_model(self, devices=None) -> GameObservationModel:
        """The run's likelihood `theta -> y_hat` (`observation_model`): its prediction
        segments and training solver budget, on `devices` (`None`: the default device),
        e.g. for exact reference posteriors of its windows (`reference_posteriors`)."""
        return observation_model(self.scenario, self.model_config, self.train_config, devices)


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
    model_config, train_config = run_config(info, str(folder / "run.json"))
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
    model = read_leaves(folder / entry["file"], like, digest=entry["sha256"], what="model")
    return TrainedRun(folder, info, scenario, model, model_config, train_config)


# Keys whose meaning changed when their defaults did (the episodes method, the box-map
# latent, latent mixtures, segmented predictions): a run must state them, since a run
# written before they existed would be read with today's defaults as another model.
REQUIRED_KEYS = {
    "model": ("latent_dim", "components", "learned_prior", "decoder_output", "decoder_widths",
              "likelihood", "prediction_segment"),
    "train": ("method",),
}  # fmt: skip


def run_config(info: dict, source: str) -> tuple[VAEConfig, TrainConfig]:
    """The `(model, train)` configuration of a run's `run.json` contents `info`; `RunError`
    naming the file (`source`) for an invalid one or one that lacks `REQUIRED_KEYS` (a run
    of an earlier release)."""
    config = info.get("config")
    if not isinstance(config, dict):
        raise RunError(f"{source}: no configuration")
    missing = [
        f"[{table}] {key}"
        for table, keys in REQUIRED_KEYS.items()
        for key in keys
        if key not in (config.get(table) or {})
    ]
    if missing:
        raise RunError(
            f"{source}: the run's configuration lacks {', '.join(missing)}: it was written "
            "by an earlier release, whose defaults differ; retrain it with this version"
        )
    try:
        return config_from_dict(config, source=source)
    except ConfigError as err:
        raise RunError(str(err)) from None


PRETRAINED = ("intersection", "intersection-elbo", "intersection-colour")  # folders


def pretrained(name: str = "intersection") -> TrainedRun:
    """A trained run shipped with the package (model and `run.json` only, no checkpoint).

    `"intersection"` (default): the default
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

    return load_run(Path(str(files("inverse_games.inference.belief") / "pretrained" / name)))
