"""Training a structured VAE through the game solver: resumable, reproducible.

Each step draws a minibatch of training windows (a fresh permutation per epoch, seeded by
`(seed, epoch)`), one reparameterisation sample per window (key `(seed, epoch, step)`),
solves the batch's games with the batched work-queue solver, and takes an Adam step on
the mean negative ELBO of the converged windows (`negative_elbo`). Because every random
number is a function of `(seed, epoch, step)` and the state is model, optimiser and
warm-start caches, a run interrupted at any step and resumed from its checkpoint computes
exactly what the uninterrupted run computes.

Warm starts: each window keeps the equilibrium of its last converged solve (its own
decoded parameters of the previous visit, one epoch earlier) and starts the next solve
there; a window never solved starts from zeros. `TrainConfig.warm_start=False` starts every
solve from zeros (bench/vae.py measures the iterations this saves).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..data import Dataset, load_dataset
from ._checkpoint import VERSION, RunError, read_run, save_checkpoint, write_leaves
from ._config import TrainConfig, VAEConfig
from ._config_io import config_from_dict, config_to_dict
from ._run import upgraded_config

# The step's pieces live in `_train_steps`, the run's setup and state in `_train_setup`;
# all of their names are re-exported here, where bench/, the tests and `_refit_run`
# import them from (`from inverse_games.inference._train import observation_model`).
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
    _SUMS,
    _accumulate,
    _batch,
    _eval_step,
    _loss,
    _nets,
    _replace_nets,
    _summary,
    _train_step,
    _unit_step,
    build_optimizer,
    kl_weight,
    learning_rate,
    noise_scale,
    observation_model,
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
) -> dict:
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
            fit's replays and the simulated windows) are split over these devices
            (default: every local device, `jax.local_devices()`; on a CPU one per core
            when the CLI or `inverse_games.use_all_cores()` has set that up). Each
            epoch's history entry records the count. Runs are bit-reproducible for a
            given count; another count changes the solves' rounding (about 1e-15), so a
            run resumed on it continues on slightly different arithmetic.

    Returns:
        The run dictionary (as in `run.json`; `load_run(out)` gives the model).

    Ctrl-C writes a checkpoint at the current step before re-raising `KeyboardInterrupt`;
    the same call again resumes exactly.
    """
    dataset = data if isinstance(data, Dataset) else load_dataset(data)
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} is a file, not a run folder")
    resuming = (out / "run.json").is_file()
    if resuming:
        run = read_run(out)
        if run["version"] != VERSION:
            raise RunError(
                f"{out}: a run of format version {run['version']} (an earlier release) can "
                "be loaded for inference but not resumed; train into a new --out folder"
            )
        saved_model, saved_train = config_from_dict(
            upgraded_config(run), source=str(out / "run.json")
        )
        model_config = saved_model if model_config is None else model_config
        train_config = saved_train if train_config is None else train_config
    model_config = VAEConfig() if model_config is None else model_config
    train_config = TrainConfig() if train_config is None else train_config
    if epochs is not None:
        train_config = eqx.tree_at(lambda c: c.epochs, train_config, epochs)
        TrainConfig.__check_init__(train_config)
    if resuming:
        _check_resume(run, dataset, model_config, train_config)
    setup = _setup(dataset, model_config, train_config)
    n_devices = training_devices(devices)
    if train_config.method == "episodes":
        if resuming and "model" in run:
            return run
        from ._train_episodes import train_by_episodes

        out.mkdir(parents=True, exist_ok=True)
        return train_by_episodes(
            dataset,
            out,
            setup,
            _initial_model(setup),
            _fresh_run(dataset, setup),
            model_config=model_config,
            train_config=train_config,
            progress=progress,
            devices=n_devices,
        )
    steps_per_epoch = len(setup.train_windows) // train_config.batch_size
    optimizer = build_optimizer(train_config.clip_value)
    dtype = jnp.result_type(float)
    if resuming:
        model, opt_state, *caches = load_state(out, run, setup)
        run["config"] = config_to_dict(model_config, train_config)
    else:
        model, opt_state, *caches = fresh_state(setup)
        out.mkdir(parents=True, exist_ok=True)
        run = _fresh_run(dataset, setup)
    train_cache, val_cache = (np.array(c) for c in caches)
    obs_model = observation_model(setup.scenario, model_config, train_config, n_devices)
    sleep = (
        (float(train_config.sleep_weight), float(train_config.sleep_spread))
        if train_config.sleep_weight > 0
        else ()
    )
    base = jax.random.PRNGKey(train_config.seed)
    steps_done = 0
    best = min((h["val_loss"] for h in run["history"]), default=np.inf)

    def checkpoint():
        nonlocal run
        state = (model, opt_state, jnp.asarray(train_cache), jnp.asarray(val_cache))
        run = save_checkpoint(out, run, state)

    from tqdm.auto import tqdm

    try:
        while run["epoch"] < train_config.epochs:
            epoch = run["epoch"]
            t0 = time.perf_counter()
            perm = np.random.default_rng([train_config.seed, epoch]).permutation(
                len(setup.train_windows)
            )
            sums = dict(run["partial"])
            bar = tqdm(
                total=steps_per_epoch,
                initial=run["step"],
                desc=f"epoch {epoch + 1}/{train_config.epochs}",
                disable=not progress,
                leave=False,
            )
            while run["step"] < steps_per_epoch:
                if max_steps is not None and steps_done >= max_steps:
                    raise _StopRequested
                step = run["step"]
                idx = perm[step * train_config.batch_size : (step + 1) * train_config.batch_size]
                batch, full = _batch(
                    setup.train_windows,
                    setup.train_anchors,
                    idx,
                    train_cache,
                    train_config.batch_size,
                )
                key = jax.random.fold_in(jax.random.fold_in(base, epoch + 1), step)
                global_step = epoch * steps_per_epoch + step
                lr = learning_rate(train_config, steps_per_epoch, global_step)
                beta = kl_weight(train_config, steps_per_epoch, global_step)
                scale = noise_scale(train_config, steps_per_epoch, global_step)
                model, opt_state, loss, terms = _train_step(
                    model,
                    opt_state,
                    batch,
                    key,
                    jnp.asarray(lr, dtype),
                    obs_model,
                    optimizer,
                    jnp.asarray(beta, dtype),
                    jnp.asarray(train_config.prior_rate, dtype),
                    jnp.asarray(scale, dtype),
                    sleep,
                )
                if not np.isfinite(float(loss)):
                    raise ValueError(
                        f"non-finite loss at epoch {epoch + 1}, step {step}; lower "
                        "[train] learning_rate or clip_value"
                    )
                if train_config.warm_start:
                    conv = np.asarray(terms.converged)
                    train_cache[idx[conv]] = np.asarray(terms.z)[conv]
                _accumulate(sums, terms, np.ones(len(idx), bool))
                run["partial"], run["step"] = sums, step + 1
                steps_done += 1
                bar.update(1)
                s = _summary(sums, "t")
                bar.set_postfix(
                    elbo=f"{-s['t_loss']:.2f}",
                    rec=f"{s['t_reconstruction']:.2f}",
                    kl=f"{s['t_kl']:.2f}",
                    failed=sums["failed"],
                )
            bar.close()
            val_sums = {k: 0 for k in _SUMS}
            vkey = jax.random.fold_in(base, 0)
            for b, start in enumerate(range(0, len(setup.val_windows), train_config.batch_size)):
                idx = np.arange(start, min(start + train_config.batch_size, len(setup.val_windows)))
                batch, _ = _batch(
                    setup.val_windows, setup.val_anchors, idx, val_cache, train_config.batch_size
                )
                _, terms = _eval_step(
                    model,
                    batch,
                    jax.random.fold_in(vkey, b),
                    obs_model,
                    jnp.asarray(train_config.kl_weight, dtype),
                )
                conv = np.asarray(terms.converged)[: len(idx)]
                val_cache[idx[conv]] = np.asarray(terms.z)[: len(idx)][conv]
                valid = np.zeros(train_config.batch_size, bool)
                valid[: len(idx)] = True
                _accumulate(val_sums, terms, valid)
            epoch_s = time.perf_counter() - t0
            entry = {"epoch": epoch + 1, **_summary(sums, "train"), **_summary(val_sums, "val")}
            entry["learning_rate"] = learning_rate(
                train_config, steps_per_epoch, (epoch + 1) * steps_per_epoch - 1
            )
            entry["epoch_s"] = epoch_s
            entry["devices"] = 1 if n_devices is None else len(n_devices)
            run["wall_s"] = run.get("wall_s", 0.0) + epoch_s
            entry["wall_s"] = run["wall_s"]
            run["history"] = run["history"] + [entry]
            run["epoch"], run["step"] = epoch + 1, 0
            run["partial"] = {k: 0 for k in _SUMS}
            if train_config.keep_models:
                name = f"models/model-{epoch + 1:05d}.eqx"
                entry["model_sha256"] = write_leaves(out / name, model)
            old_model = run.get("model", {}).get("file")
            if entry["val_loss"] < best:
                # A new name per epoch: run.json (replaced atomically by the checkpoint)
                # always names a model file whose checksum it holds.
                best = entry["val_loss"]
                name = f"model-{epoch + 1:05d}.eqx"
                run["model"] = {
                    "file": name,
                    "sha256": write_leaves(out / name, model),
                    "epoch": epoch + 1,
                }
            checkpoint()
            if progress:
                tqdm.write(
                    f"epoch {epoch + 1}/{train_config.epochs}: -ELBO train "
                    f"{entry['train_loss']:.4f}, validation {entry['val_loss']:.4f} "
                    f"(reconstruction {entry['val_reconstruction']:.4f}, KL "
                    f"{entry['val_kl']:.4f}), failed solves "
                    f"{100 * entry['train_failed_fraction']:.2f}%, {epoch_s:.0f} s"
                )
            if old_model and old_model != run["model"]["file"] and (out / old_model).exists():
                (out / old_model).unlink()
            if on_epoch is not None:
                on_epoch(out, run)
    except (KeyboardInterrupt, _StopRequested) as err:
        checkpoint()
        if isinstance(err, KeyboardInterrupt):
            raise
    return run


class _StopRequested(Exception):
    """`max_steps` reached: checkpoint and return."""
