"""Structured VAEs: learn a belief over hidden game parameters from unlabelled windows.

Encoder `q(z | y)`, prior `N(0, I)`, decoder `z -> theta` into the scenario's box of
hidden parameters, and a game-informed likelihood (solve the game with `theta`, observe
the equilibrium). `train` fits it through the differentiable solver; `load_run` opens a
trained run whose `model.sample_posterior(y, n, key=...)` samples the posterior with no
game solve.
"""

from ._checkpoint import RunError
from ._config import ConfigError, TrainConfig, VAEConfig, config_from_dict, load_config
from ._data import Windows, check_dataset, load_windows
from ._elbo import Batch, GameObservationModel, LossTerms, negative_elbo
from ._model import MLP, StructuredVAE, gaussian_kl
from ._run import TrainedRun, load_run
from ._train import train

__all__ = [
    "MLP",
    "Batch",
    "ConfigError",
    "GameObservationModel",
    "LossTerms",
    "RunError",
    "StructuredVAE",
    "TrainConfig",
    "TrainedRun",
    "VAEConfig",
    "Windows",
    "check_dataset",
    "config_from_dict",
    "gaussian_kl",
    "load_config",
    "load_run",
    "load_windows",
    "negative_elbo",
    "train",
]
