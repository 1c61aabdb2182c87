"""`train`: a structured VAE trained on a dataset folder into a run folder, resumably.

The method is the run's `[train] method`: `"episodes"` (the default,
`_train_episodes.train_by_episodes`) or `"elbo"` (the paper's, `_train_elbo.train_by_elbo`).
`train` resolves the configuration (a resumed run's own unless given), checks that a
resumed run matches the dataset and configuration, sets the run up and hands it to the
method; it returns a `TrainResult`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

import equinox as eqx
import jax

from ...data import Dataset, load_dataset
from ..belief._checkpoint import read_run
from ..belief._config import TrainConfig, VAEConfig
from ..belief._config_io import config_to_dict
from ..belief._likelihood import observation_model  # noqa: F401, E402
from ..belief._run import run_config
from ._result import TrainResult
from ._train_elbo import train_by_elbo
from ._train_episodes import train_by_episodes

# The step's pieces live in `_train_steps`, the run's setup and state in `_train_setup`;
# these names are re-exported here for bench/ and the tests.
from ._train_setup import (  # noqa: F401
    _check_resume,
    _fresh_run,
    _initial_model,
    _Setup,
    _setup,
    fresh_state,
    load_state,
)
from ._train_steps import (  # noqa: F401
    build_optimizer,
    kl_weight,
    learning_rate,
    noise_scale,
    training_devices,
)


def train(
    data: str | Path | Dataset,
    out: str | Path,
    *,
    model_config: VAEConfig | None = None,
    train_config: TrainConfig | None = None,
    epochs: int | None = None,
    max_steps: int | None = None,
    progress: bool = True,
    on_epoch: Callable[[Path, dict], None] | None = None,
    devices: Sequence[jax.Device] | None = None,
) -> TrainResult:
    """Train (or resume training) a structured VAE on a dataset folder.

    Args:
        data: dataset folder (or an open `Dataset`).
        out: run folder; if it holds a run, training resumes from its checkpoint (the
            dataset and configuration must match; `epochs` may be raised).
        model_config, train_config: defaults `VAEConfig()`, `TrainConfig()`; when
            resuming, `None` means the run's own.
        epochs: overrides `train_config.epochs`.
        max_steps: stop (with a checkpoint) after this many steps of this call.
        progress: show a progress bar.
        on_epoch: called as `on_epoch(out, run)` after every epoch's checkpoint (the CLI
            plots the learning curve there).
        devices: the game solves (the ELBO steps; for `method="episodes"` the episode
            fit's replays and the simulated windows) are split over these devices, for
            example `jax.local_devices()` (on a CPU one per core after
            `inverse_games.use_all_cores()`; the CLI passes them); `None` (default) is
            the default device, as everywhere in the library (`check_devices`). Each
            epoch's history entry records the count. Runs are bit-reproducible for a
            given count; another count changes the solves' rounding (about 1e-15), so a
            run resumed on it continues on slightly different arithmetic.

    Returns:
        The run's record (`TrainResult`: its `info` is `run.json`, its `load()` the
        trained model).

    Ctrl-C writes a checkpoint at the current step before re-raising `KeyboardInterrupt`;
    the same call again resumes exactly.
    """
    dataset = data if isinstance(data, Dataset) else load_dataset(data)
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} is a file, not a run folder")
    run = read_run(out) if (out / "run.json").is_file() else None
    model_config, train_config = _configs(run, out, model_config, train_config, epochs)
    if run is not None:
        _check_resume(run, dataset, model_config, train_config)
    setup = _setup(dataset, model_config, train_config)
    n_devices = training_devices(devices)
    out.mkdir(parents=True, exist_ok=True)
    if train_config.method == "episodes":
        if run is None or "model" not in run:
            model, run = _initial_model(setup), _fresh_run(dataset, setup)
            run = train_by_episodes(
                dataset, out, setup, model, run, model_config=model_config,
                train_config=train_config, progress=progress, devices=n_devices,
            )  # fmt: skip
        return TrainResult(out, run)
    if run is None:
        state, run = fresh_state(setup), _fresh_run(dataset, setup)
    else:
        state = load_state(out, run, setup)
        run["config"] = config_to_dict(model_config, train_config)
    run = train_by_elbo(
        out, setup, run, state, max_steps=max_steps, progress=progress, on_epoch=on_epoch,
        devices=n_devices,
    )  # fmt: skip
    return TrainResult(out, run)


def _configs(run, out, model_config, train_config, epochs):
    """The configuration to train with: the given one, else a resumed run's own, else the
    defaults; `epochs` overrides `[train] epochs`."""
    if run is not None:
        saved_model, saved_train = run_config(run, str(out / "run.json"))
        model_config = saved_model if model_config is None else model_config
        train_config = saved_train if train_config is None else train_config
    model_config = VAEConfig() if model_config is None else model_config
    train_config = TrainConfig() if train_config is None else train_config
    if epochs is not None:
        train_config = eqx.tree_at(lambda c: c.epochs, train_config, epochs)
        TrainConfig.__check_init__(train_config)
    return model_config, train_config
