"""The pieces of one training step of `train`: the optimiser, the schedules, the compiled
steps and the batches, with the running sums they feed.

`build_optimizer` (clipping, then Adam's scaling), the per-step schedules of the learning
rate, the KL weight and the likelihood's noise factor (evaluated on the host, so that one
compiled step serves every schedule), the jitted training and evaluation steps on the
negative ELBO (plus the optional sleep loss), the observation model a run solves with,
the assembly of fixed-size padded `Batch`es from the windows and their warm-start cache,
and the per-epoch sums (`_SUMS`, `_accumulate`, `_summary`) that the loop and the run's
history report.
"""

from __future__ import annotations

import functools
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax

from ..._devices import check_devices
from ..belief._config import TrainConfig
from ..belief._data import Windows
from ..belief._likelihood import Batch
from ..belief._model import StructuredVAE, moment_matched_prior
from ._elbo import negative_elbo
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


def training_devices(devices) -> tuple | None:
    """The devices a training run shards its solves over (`check_devices`: `None` or one
    device is no sharding)."""
    return check_devices(devices, "train")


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
