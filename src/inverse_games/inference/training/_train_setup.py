"""What a training run derives from its dataset and configuration, and its state.

`_setup` checks the dataset and loads the training and validation windows (with their
segment anchors) into a `_Setup`; from it come the initial model, the state of a fresh
run (`fresh_state`: model, optimiser state and zero warm-start caches) or of a
checkpoint (`load_state`), the new run dictionary of `run.json` (`_fresh_run`), and the
check that a resumed run has the same dataset and configuration (`_check_resume`).
"""

from __future__ import annotations

from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ...data import Dataset, scenario_config
from ..belief._checkpoint import FORMAT, VERSION, RunError, read_leaves
from ..belief._config import TrainConfig, VAEConfig
from ..belief._config_io import config_to_dict
from ..belief._data import check_dataset, dataset_fingerprint, load_windows
from ..belief._model import StructuredVAE, initial_noise
from ..belief._run import run_config
from ._train_steps import _SUMS, _nets, build_optimizer


class _Setup(eqx.Module):
    """Everything a run derives from its dataset and configuration."""

    scenario: object
    model_config: VAEConfig
    train_config: TrainConfig
    train_windows: object
    val_windows: object
    train_anchors: object
    val_anchors: object
    n_z: int
    dataset_noise: float


def _setup(dataset: Dataset, model_config: VAEConfig, train_config: TrainConfig) -> _Setup:
    scenario = check_dataset(dataset)
    train_w = load_windows(dataset, "train", skip_failed=train_config.skip_failed_windows)
    val_w = load_windows(dataset, "val", skip_failed=train_config.skip_failed_windows)
    if len(train_w) < train_config.batch_size:
        raise ValueError(
            f"{dataset.folder}: {len(train_w)} training windows, fewer than one batch of "
            f"{train_config.batch_size}"
        )
    if len(val_w) == 0:
        raise ValueError(f"{dataset.folder}: no validation windows")
    if 0 < train_config.val_windows < len(val_w):
        rng = np.random.default_rng([train_config.seed, 7])
        val_w = val_w.take(np.sort(rng.choice(len(val_w), train_config.val_windows, replace=False)))
    dtype = jnp.result_type(float)
    params = scenario.with_hidden(
        jnp.asarray(train_w.known[0], dtype), jnp.asarray(train_w.truth[0], dtype)
    )
    n_z = scenario.game().mcp_size(dtype, params)
    window = int(dataset.manifest["window"])
    segment = model_config.prediction_segment
    anchors = [w.anchors(segment, window) for w in (train_w, val_w)]
    noise = float(dataset.manifest.get("observation_noise", 0.0))
    return _Setup(scenario, model_config, train_config, train_w, val_w, *anchors, n_z, noise)


def _initial_model(setup: _Setup) -> StructuredVAE:
    obs = setup.train_windows.observations
    key = jax.random.fold_in(jax.random.PRNGKey(setup.train_config.seed), 0)
    obs_std = obs.std(0) + 1e-5
    noise = initial_noise(setup.model_config, setup.dataset_noise, obs_std)
    return StructuredVAE(
        setup.model_config, obs.mean(0), obs_std, setup.scenario.hidden_box, key=key, noise=noise
    )


def fresh_state(setup: _Setup) -> tuple:
    """`(model, opt_state, train_cache, val_cache)` of a new run (zero caches)."""
    model = _initial_model(setup)
    optimizer = build_optimizer(setup.train_config.clip_value)
    opt_state = optimizer.init(eqx.filter(_nets(model), eqx.is_inexact_array))
    dtype = jnp.result_type(float)
    k = setup.model_config.components
    caches = tuple(
        jnp.zeros((a.shape[0], k, a.shape[1], setup.n_z), dtype)
        for a in (setup.train_anchors, setup.val_anchors)
    )
    return (model, opt_state, *caches)


def load_state(folder: Path, run: dict, setup: _Setup) -> tuple:
    """The state of a run's checkpoint (checked against `setup`'s shapes)."""
    ck = run.get("checkpoint")
    if ck is None:
        raise RunError(f"{folder}: run.json names no checkpoint")
    return read_leaves(
        folder / ck["file"], fresh_state(setup), digest=ck["sha256"], what="checkpoint"
    )


def _fresh_run(dataset: Dataset, setup: _Setup) -> dict:
    return {
        "format": FORMAT,
        "version": VERSION,
        "scenario": scenario_config(setup.scenario),
        "dataset": dataset_fingerprint(dataset),
        "config": config_to_dict(setup.model_config, setup.train_config),
        "sizes": {
            "obs_dim": int(setup.train_windows.observations.shape[1]),
            "hidden_dim": len(setup.scenario.hidden_box[0]),
            "n_z": int(setup.n_z),
            "segments": int(setup.train_anchors.shape[1]),
            "train_windows": len(setup.train_windows),
            "val_windows": len(setup.val_windows),
            "skipped_train_windows": setup.train_windows.skipped,
        },
        "epoch": 0,
        "step": 0,
        "history": [],
        "partial": {k: 0 for k in _SUMS},
        "wall_s": 0.0,
    }


def _check_resume(run: dict, dataset: Dataset, model_config: VAEConfig, train_config: TrainConfig):
    if run["dataset"] != dataset_fingerprint(dataset):
        raise RunError(
            f"the run was trained on another dataset ({run['dataset']['scenario']['name']}, "
            f"{run['dataset']['episodes']} episodes, seed {run['dataset']['seed']}) than "
            f"{dataset.folder}; use a new --out folder"
        )
    saved = config_to_dict(*run_config(run, "run.json"))
    new = config_to_dict(model_config, train_config)
    diff = [
        f"[{t}] {k}: {saved[t].get(k)!r} in the run, {v!r} now"
        for t in new
        for k, v in new[t].items()
        if saved[t].get(k) != v and (t, k) != ("train", "epochs")
    ]
    if diff:
        raise RunError(
            "cannot resume with another configuration (" + "; ".join(diff) + "); use a new "
            "--out folder, or the run's own configuration"
        )
