"""Early stopping on a held-out loss, for the image path's fits (`fit_multimodal`,
`fit_feature_decoder`).

Why the fits need it: the frames of one episode are near-copies of each other, so a
network soon learns to recognise an episode and recall its goal, and its held-out loss
rises after a few hundred steps while the training loss keeps falling. The network of
the lowest held-out loss is the one kept; with a `patience` the fit also stops once that
many steps have passed without a lower one (the image path's CNN was best at step 500 of
6000, and the rest of the fit took three quarters of its time).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np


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
