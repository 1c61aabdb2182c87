"""What the training functions return: the run's record, not a bare dictionary."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from ..belief._model import StructuredVAE
from ..belief._run import TrainedRun, load_run


@dataclasses.dataclass(frozen=True)
class TrainResult:
    """A run folder after `train`, `refit_run` or `train_multimodal`.

    Attributes:
        folder: the run folder.
        info: the contents of its `run.json` (configuration, dataset fingerprint, sizes,
            `history`, the best model's file and checksum, and for a camera run its
            `multimodal` entry).
    """

    folder: Path
    info: dict

    @property
    def history(self) -> list[dict]:
        """One entry per finished epoch (the episodes method has one), with its losses,
        the share of failed solves and the wall time."""
        return list(self.info.get("history", []))

    @property
    def finished(self) -> bool:
        """A model was written (False after a `max_steps` stop before the first epoch)."""
        return "model" in self.info

    @property
    def best_epoch(self) -> int | None:
        """The epoch of the model `load_run` returns (None before the first epoch)."""
        return int(self.info["model"]["epoch"]) if self.finished else None

    @property
    def failed_fraction(self) -> float | None:
        """The last epoch's share of training windows whose game solve did not converge
        (they are left out of that step's loss); None before the first epoch or for the
        episodes method, whose failures are counted per episode (`history[0]`)."""
        last = self.history[-1] if self.history else {}
        return last.get("train_failed_fraction")

    @property
    def multimodal(self) -> dict | None:
        """A camera run's image-path record (`train_multimodal`), else None."""
        return self.info.get("multimodal")

    def load(self, *, epoch: int | None = None) -> TrainedRun:
        """The run opened for inference (`load_run(folder, epoch=epoch)`)."""
        return load_run(self.folder, epoch=epoch)


@dataclasses.dataclass(frozen=True)
class RefitResult:
    """What `refit` returns.

    Attributes:
        model: the refitted model (prior and encoder; decoder and noise unchanged).
        rounds: one record per round: `round`, the final `fit_loss`, the `converged` share
            of the simulations and the prior's `prior_weights`.
    """

    model: StructuredVAE
    rounds: list[dict]
