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

import functools
import math
import time
from collections.abc import Callable
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax

from ..data import Dataset, load_dataset, scenario_config
from ..solver import SemismoothNewton
from ._checkpoint import (
    FORMAT,
    VERSION,
    RunError,
    read_leaves,
    read_run,
    save_checkpoint,
    write_leaves,
)
from ._config import TrainConfig, VAEConfig, config_from_dict, config_to_dict
from ._data import Windows, check_dataset, dataset_fingerprint, load_windows
from ._elbo import Batch, GameObservationModel, negative_elbo
from ._model import StructuredVAE, initial_noise, moment_matched_prior
from ._run import upgraded_config
from ._sleep import sleep_loss

_SUMS = ("loss", "reconstruction", "kl", "used", "failed", "valid", "iterations")


def _nets(model: StructuredVAE) -> tuple:
    """The trained parts: both networks, the prior's component weights and the
    observation noise (whose gradient is zero unless it is learned,
    `StructuredVAE.noise_std`)."""
    return (
        model.encoder,
        model.decoder,
        model.prior_logits,
        model.prior_means,
        model.prior_log_stds,
        model.log_noise,
    )


def _replace_nets(model: StructuredVAE, nets) -> StructuredVAE:
    return eqx.tree_at(_nets, model, nets)


def _loss(nets, model, batch, observation_model, key, kl_weight, noise_scale, sleep):
    model = _replace_nets(model, nets)
    k_wake, k_sleep = jax.random.split(key)
    loss, terms = negative_elbo(
        model,
        batch,
        observation_model,
        key=k_wake if sleep else key,
        kl_weight=kl_weight,
        noise_scale=noise_scale,
    )
    if sleep:  # (weight, spread): a Python tuple, so this branch is resolved at trace time
        weight, spread = sleep
        loss = loss + weight * sleep_loss(
            model, batch, observation_model, terms, key=k_sleep, spread=spread
        )
    return loss, terms


@eqx.filter_jit
def _train_step(
    model,
    opt_state,
    batch,
    key,
    lr,
    observation_model,
    optimizer,
    kl_weight,
    prior_rate,
    noise_scale=1.0,
    sleep=(),
):
    # Only the networks (and a learned noise) are trained: the normaliser and the box are
    # data. The learning rate and the KL weight are arguments (schedules are evaluated on
    # the host), so that one compiled step serves every schedule and run length.
    nets = _nets(model)
    (loss, terms), grads = eqx.filter_value_and_grad(_loss, has_aux=True)(
        nets, model, batch, observation_model, key, kl_weight, noise_scale, sleep
    )
    updates, opt_state = optimizer.update(grads, opt_state, eqx.filter(nets, eqx.is_inexact_array))
    updates = jax.tree_util.tree_map(lambda u: -lr * u, updates)
    model = _replace_nets(model, eqx.apply_updates(nets, updates))
    model = moment_matched_prior(
        model, terms.log_weights, terms.means, terms.stds, terms.used, prior_rate
    )
    return model, opt_state, loss, terms


@eqx.filter_jit
def _eval_step(model, batch, key, observation_model, kl_weight):
    return negative_elbo(model, batch, observation_model, key=key, kl_weight=kl_weight)


def _unit_step(count):
    return 1.0


@functools.lru_cache(maxsize=16)
def build_optimizer(clip_value: float) -> optax.GradientTransformation:
    """Element-wise clipping, then Adam's scaling; the step is then multiplied by
    `-learning_rate(...)` (so the state has the layout of `optax.adam` with a schedule).
    Cached: the same object for the same clip value, so compiled steps are reused."""
    return optax.chain(
        optax.clip(clip_value),
        optax.chain(optax.scale_by_adam(), optax.scale_by_schedule(_unit_step)),
    )


def kl_weight(config: TrainConfig, steps_per_epoch: int, step: int) -> float:
    """The KL weight of global step `step` (0-based): `kl_weight`, reached linearly over
    the first `kl_warmup_epochs` epochs."""
    ramp = config.kl_warmup_epochs * steps_per_epoch
    if ramp <= 0:
        return config.kl_weight
    return config.kl_weight * min(1.0, (step + 1) / ramp)


def noise_scale(config: TrainConfig, steps_per_epoch: int, step: int) -> float:
    """The factor on the likelihood's noise at global step `step`: `noise_anneal_factor`
    at the start, falling geometrically to 1 over `noise_anneal_epochs` epochs."""
    ramp = config.noise_anneal_epochs * steps_per_epoch
    if ramp <= 0 or config.noise_anneal_factor == 1:
        return 1.0
    t = min(1.0, step / ramp)
    return float(config.noise_anneal_factor ** (1.0 - t))


def learning_rate(config: TrainConfig, steps_per_epoch: int, step: int) -> float:
    """The learning rate of global step `step` (0-based): constant, or a cosine decay
    from `learning_rate` to `final_lr_fraction * learning_rate` over the run."""
    if config.schedule == "constant":
        return config.learning_rate
    total = config.epochs * steps_per_epoch
    t = min(step, total) / total
    alpha = config.final_lr_fraction
    return config.learning_rate * ((1 - alpha) * 0.5 * (1 + math.cos(math.pi * t)) + alpha)


def observation_model(
    scenario, model_config: VAEConfig, train_config: TrainConfig
) -> GameObservationModel:
    """The prediction of a run: its segments, solved with the training budget."""
    solver = SemismoothNewton(
        max_iterations=train_config.solver_max_iterations, atol=train_config.solver_atol
    )
    return GameObservationModel(scenario, solver, segment=model_config.prediction_segment)


def _batch(
    windows: Windows, anchors: np.ndarray, idx: np.ndarray, cache: np.ndarray, size: int
) -> Batch:
    """A batch of exactly `size` rows (padding repeats row 0, marked invalid); `anchors`
    `(N, S, nx)` are the windows' segment starts."""
    valid = np.zeros(size, bool)
    valid[: len(idx)] = True
    full = np.concatenate([idx, np.full(size - len(idx), idx[0], dtype=idx.dtype)])
    return Batch(
        observations=jnp.asarray(windows.observations[full]),
        initial_states=jnp.asarray(anchors[full]),
        known=jnp.asarray(windows.known[full]),
        warm_starts=jnp.asarray(cache[full]),
        valid=jnp.asarray(valid),
    ), full


def _accumulate(sums: dict, terms, valid: np.ndarray) -> None:
    used = np.asarray(terms.used)
    sums["loss"] += float(np.sum((np.asarray(terms.reconstruction) + np.asarray(terms.kl))[used]))
    sums["reconstruction"] += float(np.sum(np.asarray(terms.reconstruction)[used]))
    sums["kl"] += float(np.sum(np.asarray(terms.kl)[used]))
    sums["used"] += int(used.sum())
    sums["failed"] += int((valid & ~np.asarray(terms.converged)).sum())
    sums["valid"] += int(valid.sum())
    sums["iterations"] += int(np.asarray(terms.iterations)[valid].sum())


def _summary(sums: dict, prefix: str) -> dict:
    used, valid = max(sums["used"], 1), max(sums["valid"], 1)
    return {
        f"{prefix}_loss": sums["loss"] / used,
        f"{prefix}_reconstruction": sums["reconstruction"] / used,
        f"{prefix}_kl": sums["kl"] / used,
        f"{prefix}_failed_fraction": sums["failed"] / valid,
        f"{prefix}_iterations_mean": sums["iterations"] / valid,
    }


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
    saved = upgraded_config(run)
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
    obs_model = observation_model(setup.scenario, model_config, train_config)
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
