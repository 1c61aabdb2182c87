"""`train` with `[train] method = "elbo"`: the paper's training through the game solver.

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

A failed solve is a window whose game the Newton solver did not solve to tolerance within
`solver_max_iterations` (a hard game for the decoded parameters, often early in
training): it is left out of that step's loss, and its share is shown as `failed`.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from ..belief._checkpoint import save_checkpoint, write_leaves
from ..belief._config import TrainConfig
from ..belief._likelihood import observation_model
from ._train_setup import _Setup
from ._train_steps import (
    _SUMS,
    _accumulate,
    _batch,
    _eval_step,
    _summary,
    _train_step,
    build_optimizer,
    kl_weight,
    learning_rate,
    noise_scale,
)

FAILED_NOTE = (
    "failed = windows whose game the solver did not solve to tolerance; they are left "
    "out of the step's loss"
)


class _StopRequested(Exception):
    """`max_steps` reached: checkpoint and return."""


class _ElboLoop:
    """The state of an ELBO run between steps: model, optimiser, warm-start caches and
    the run record; each method is one named stage of an epoch."""

    def __init__(self, out: Path, setup: _Setup, run: dict, state, devices):
        cfg: TrainConfig = setup.train_config
        self.out, self.setup, self.cfg, self.run = out, setup, cfg, run
        self.model, self.opt_state, train_cache, val_cache = state
        self.train_cache, self.val_cache = np.array(train_cache), np.array(val_cache)
        self.devices = devices
        self.obs_model = observation_model(setup.scenario, setup.model_config, cfg, devices)
        self.optimizer = build_optimizer(cfg.clip_value)
        self.sleep = (
            (float(cfg.sleep_weight), float(cfg.sleep_spread)) if cfg.sleep_weight > 0 else ()
        )
        self.steps_per_epoch = len(setup.train_windows) // cfg.batch_size
        self.base = jax.random.PRNGKey(cfg.seed)
        self.dtype = jnp.result_type(float)
        self.best = min((h["val_loss"] for h in run["history"]), default=np.inf)
        self.steps_done = 0

    def checkpoint(self) -> None:
        state = (self.model, self.opt_state, jnp.asarray(self.train_cache),
                 jnp.asarray(self.val_cache))  # fmt: skip
        self.run = save_checkpoint(self.out, self.run, state)

    def step(self, epoch: int, perm: np.ndarray, sums: dict) -> None:
        """One Adam step on the next minibatch of the epoch's permutation."""
        cfg, run, step = self.cfg, self.run, self.run["step"]
        idx = perm[step * cfg.batch_size : (step + 1) * cfg.batch_size]
        s = self.setup
        batch, _ = _batch(s.train_windows, s.train_anchors, idx, self.train_cache, cfg.batch_size)
        key = jax.random.fold_in(jax.random.fold_in(self.base, epoch + 1), step)
        global_step = epoch * self.steps_per_epoch + step
        schedule = [
            jnp.asarray(f(cfg, self.steps_per_epoch, global_step), self.dtype)
            for f in (learning_rate, kl_weight, noise_scale)
        ]
        self.model, self.opt_state, loss, terms = _train_step(
            self.model, self.opt_state, batch, key, schedule[0], self.obs_model,
            self.optimizer, schedule[1], jnp.asarray(cfg.prior_rate, self.dtype),
            schedule[2], self.sleep,
        )  # fmt: skip
        if not np.isfinite(float(loss)):
            raise ValueError(
                f"non-finite loss at epoch {epoch + 1}, step {step}; lower "
                "[train] learning_rate or clip_value"
            )
        if cfg.warm_start:
            conv = np.asarray(terms.converged)
            self.train_cache[idx[conv]] = np.asarray(terms.z)[conv]
        _accumulate(sums, terms, np.ones(len(idx), bool))
        run["partial"], run["step"] = sums, step + 1
        self.steps_done += 1

    def train_steps(self, epoch: int, max_steps: int | None, progress: bool) -> dict:
        """The epoch's remaining steps; their running sums."""
        from tqdm.auto import tqdm

        cfg = self.cfg
        perm = np.random.default_rng([cfg.seed, epoch]).permutation(len(self.setup.train_windows))
        sums = dict(self.run["partial"])
        bar = tqdm(total=self.steps_per_epoch, initial=self.run["step"],
                   desc=f"epoch {epoch + 1}/{cfg.epochs}", disable=not progress,
                   leave=False)  # fmt: skip
        try:
            while self.run["step"] < self.steps_per_epoch:
                if max_steps is not None and self.steps_done >= max_steps:
                    raise _StopRequested
                self.step(epoch, perm, sums)
                bar.update(1)
                s = _summary(sums, "t")
                bar.set_postfix(elbo=f"{-s['t_loss']:.2f}", rec=f"{s['t_reconstruction']:.2f}",
                                kl=f"{s['t_kl']:.2f}", failed=sums["failed"])  # fmt: skip
        finally:
            bar.close()
        return sums

    def validate(self) -> dict:
        """The validation windows' sums, with fixed noise so that epochs compare."""
        cfg, s = self.cfg, self.setup
        val_sums = {k: 0 for k in _SUMS}
        vkey = jax.random.fold_in(self.base, 0)
        for b, start in enumerate(range(0, len(s.val_windows), cfg.batch_size)):
            idx = np.arange(start, min(start + cfg.batch_size, len(s.val_windows)))
            batch, _ = _batch(s.val_windows, s.val_anchors, idx, self.val_cache, cfg.batch_size)
            _, terms = _eval_step(self.model, batch, jax.random.fold_in(vkey, b), self.obs_model,
                                  jnp.asarray(cfg.kl_weight, self.dtype))  # fmt: skip
            conv = np.asarray(terms.converged)[: len(idx)]
            self.val_cache[idx[conv]] = np.asarray(terms.z)[: len(idx)][conv]
            valid = np.zeros(cfg.batch_size, bool)
            valid[: len(idx)] = True
            _accumulate(val_sums, terms, valid)
        return val_sums

    def finish_epoch(self, epoch: int, sums: dict, val_sums: dict, epoch_s: float) -> dict:
        """The epoch's history entry, its models written and the checkpoint."""
        cfg, run, n = self.cfg, self.run, self.steps_per_epoch
        entry = {"epoch": epoch + 1, **_summary(sums, "train"), **_summary(val_sums, "val")}
        entry["learning_rate"] = learning_rate(cfg, n, (epoch + 1) * n - 1)
        entry["epoch_s"] = epoch_s
        entry["devices"] = 1 if self.devices is None else len(self.devices)
        run["wall_s"] = run.get("wall_s", 0.0) + epoch_s
        entry["wall_s"] = run["wall_s"]
        run["history"] = run["history"] + [entry]
        run["epoch"], run["step"], run["partial"] = epoch + 1, 0, {k: 0 for k in _SUMS}
        if cfg.keep_models:
            entry["model_sha256"] = write_leaves(
                self.out / f"models/model-{epoch + 1:05d}.eqx", self.model
            )
        old_model = run.get("model", {}).get("file")
        if entry["val_loss"] < self.best:
            # A new name per epoch: run.json (replaced atomically by the checkpoint)
            # always names a model file whose checksum it holds.
            self.best = entry["val_loss"]
            name = f"model-{epoch + 1:05d}.eqx"
            digest = write_leaves(self.out / name, self.model)
            run["model"] = {"file": name, "sha256": digest, "epoch": epoch + 1}
        self.checkpoint()
        if old_model and old_model != self.run["model"]["file"]:
            (self.out / old_model).unlink(missing_ok=True)
        return entry


def _report(entry: dict, epochs: int) -> str:
    return (
        f"epoch {entry['epoch']}/{epochs}: -ELBO train {entry['train_loss']:.4f}, validation "
        f"{entry['val_loss']:.4f} (reconstruction {entry['val_reconstruction']:.4f}, KL "
        f"{entry['val_kl']:.4f}), failed solves {100 * entry['train_failed_fraction']:.2f}% "
        f"(left out of the loss), {entry['epoch_s']:.0f} s"
    )


def train_by_elbo(
    out: Path,
    setup: _Setup,
    run: dict,
    state,
    *,
    max_steps: int | None,
    progress: bool,
    on_epoch: Callable[[Path, dict], None] | None,
    devices,
) -> dict:
    """Epochs of ELBO steps (module docstring) from `state` (model, optimiser state and
    the two warm-start caches) until `[train] epochs`; the run dictionary. Ctrl-C and
    `max_steps` write a checkpoint at the current step (Ctrl-C then re-raises)."""
    loop = _ElboLoop(out, setup, run, state, devices)
    if progress and loop.run["epoch"] < loop.cfg.epochs:
        from tqdm.auto import tqdm

        tqdm.write(f"training by the ELBO; {FAILED_NOTE}")
    try:
        while loop.run["epoch"] < loop.cfg.epochs:
            epoch, t0 = loop.run["epoch"], time.perf_counter()
            sums = loop.train_steps(epoch, max_steps, progress)
            entry = loop.finish_epoch(epoch, sums, loop.validate(), time.perf_counter() - t0)
            if progress:
                from tqdm.auto import tqdm

                tqdm.write(_report(entry, loop.cfg.epochs))
            if on_epoch is not None:
                on_epoch(out, loop.run)
    except (KeyboardInterrupt, _StopRequested) as err:
        loop.checkpoint()
        if isinstance(err, KeyboardInterrupt):
            raise
    return loop.run
