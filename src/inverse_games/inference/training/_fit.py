"""The one minibatch fit of a network to fixed targets, with early stopping.

Every fit of an encoder or a decoder to fixed targets (the encoder to simulated pairs,
`fit_encoder`; the image path, `fit_multimodal`; the image decoder,
`fit_feature_decoder`) is the same loop: Adam with a cosine decay to 5% of the learning
rate and gradients clipped to a global norm of 10, one minibatch a step drawn by the fit's
own `sample(rng)`, and optionally a held-out loss measured every `check_every` steps
(`EarlyStopping`). `minibatch_fit` is that loop; it returns a `FitResult`.

Why the image path's fits need early stopping: the frames of one episode are near-copies
of each other, so a network soon learns to recognise an episode and recall its goal, and
its held-out loss rises after a few hundred steps while the training loss keeps falling.
The network of the lowest held-out loss is the one kept; with a `patience` the fit also
stops once that many steps have passed without a lower one (the image path's CNN was best
at step 500 of 6000, and the rest of the fit took three quarters of its time).
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from typing import Any, Generic, TypeVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax

M = TypeVar("M")


@dataclasses.dataclass(frozen=True)
class FitResult(Generic[M]):
    """What a fit to fixed targets returns.

    Attributes:
        model: the fitted model (with early stopping, the one of the lowest held-out
            loss).
        losses: `(steps_done,)` the training loss of every step.
        validation: `(step, held-out loss)` pairs, in the order measured (empty without a
            held-out set).
    """

    model: M
    losses: np.ndarray
    validation: list[tuple[int, float]] = dataclasses.field(default_factory=list)

    @property
    def best_step(self) -> int | None:
        """The step of the lowest held-out loss (None without a held-out set)."""
        if not self.validation:
            return None
        return min(self.validation, key=lambda sv: sv[1])[0]


class EarlyStopping:
    """The held-out loss `loss(model)` of the fit `name`, measured by `check`; the best
    model, its step and every `(step, loss)` pair measured."""

    def __init__(self, name: str, loss: Callable[[Any], Any], patience: int | None = None):
        if patience is not None and not (isinstance(patience, int) and patience >= 1):
            raise ValueError(f"{name}: patience must be an integer >= 1 or None: {patience!r}")
        self.name, self.loss, self.patience = name, loss, patience
        self.history: list[tuple[int, float]] = []
        self.best: tuple[float, Any, int] = (np.inf, None, 0)

    def check(self, step: int, model) -> bool:
        """Measure the held-out loss of `model` at `step`; True when the fit should stop
        (`patience` steps without a lower loss). A non-finite loss raises
        `FloatingPointError`."""
        v = float(self.loss(model))
        if not np.isfinite(v):
            raise FloatingPointError(
                f"{self.name}: the held-out loss is {v} at step {step} (the fit diverged; "
                "lower the learning rate)"
            )
        self.history.append((step, v))
        if v < self.best[0]:
            self.best = (v, model, step)
        return self.patience is not None and step - self.best[2] >= self.patience

    @property
    def best_model(self):
        return self.best[1]


@functools.lru_cache(maxsize=8)
def adam_cosine(learning_rate: float, steps: int) -> optax.GradientTransformation:
    """Adam with a cosine decay to 5% over `steps`, gradients clipped to global norm 10.
    One object per setting, so that `adam_step` is compiled once, not once per fit."""
    schedule = optax.cosine_decay_schedule(learning_rate, steps, alpha=0.05)
    return optax.chain(optax.clip_by_global_norm(10.0), optax.adam(schedule))


@eqx.filter_jit
def adam_step(loss_fn, module, opt_state, optimizer, *args):
    """One step of `optimizer` on `loss_fn(module, *args)` over `module`'s arrays: the
    moved module, the new optimiser state and the loss."""
    loss, grads = eqx.filter_value_and_grad(loss_fn)(module, *args)
    updates, opt_state = optimizer.update(grads, opt_state, eqx.filter(module, eqx.is_array))
    return eqx.apply_updates(module, updates), opt_state, loss


def minibatch_fit(
    loss_fn: Callable[..., Any],
    module: M,
    sample: Callable[[np.random.Generator], tuple],
    *,
    key,
    steps: int,
    learning_rate: float,
    name: str,
    validation: Callable[[M], Any] | None = None,
    check_every: int = 250,
    patience: int | None = None,
    progress: bool = False,
    desc: str | None = None,
) -> FitResult[M]:
    """`steps` Adam steps (`adam_cosine`) on `loss_fn(module, *sample(rng))`.

        `sample(rng)` draws the step's minibatch with a NumPy generator seeded from `key`.
        `validation(module)`: the held-out loss, measured every `check_every` steps and after
        the last; the module of the lowest is returned, and with a `patience` the fit stops
        that many steps after it (`EarlyStopping`; a non-finite held-out loss raises
        `FloatingPointError` naming the fit, `name`). `progress`: a bar (labelled `desc`, default
    `name`) with the last held-out loss.
    """
    from tqdm.auto import tqdm

    steps = int(steps)
    optimizer = adam_cosine(float(learning_rate), steps)
    opt_state = optimizer.init(eqx.filter(module, eqx.is_array))
    rng = np.random.default_rng(int(jax.random.randint(key, (), 0, 2**31 - 1)))
    stopping = None if validation is None else EarlyStopping(name, validation, patience)
    losses = []
    bar = tqdm(total=steps, desc=desc or name, unit="step", disable=not progress)
    for step in range(steps + 1):
        if stopping is not None and (step % check_every == 0 or step == steps):
            stop = stopping.check(step, module)
            bar.set_postfix(held_out=f"{stopping.history[-1][1]:.3f}", refresh=False)
            if stop:
                break
        if step == steps:
            break
        module, opt_state, loss = adam_step(loss_fn, module, opt_state, optimizer, *sample(rng))
        losses.append(loss)  # kept on the device: no host sync per step
        bar.update(1)
    bar.close()
    losses = np.asarray(jnp.stack(losses)) if losses else np.zeros((0,))
    if stopping is None:
        return FitResult(module, losses)
    return FitResult(stopping.best_model, losses, stopping.history)
