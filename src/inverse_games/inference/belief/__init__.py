"""The belief: structured VAEs over hidden game parameters, their runs on disk, and the
pretrained ones.

`StructuredVAE` is the model (encoder `q(c, z | y)`, a prior with `K` learned Gaussian
components or the paper's `N(0, I)`, decoder `z -> theta` into the scenario's box of
hidden parameters); `GameObservationModel` its game-informed likelihood (solve the game
with `theta`, observe the equilibrium). `MultiModalVAE` adds camera frames (a frame
expert fused with the trajectory encoder, and an image decoder `FeatureDecoder`).
`load_run` opens a trained run folder and `pretrained` one shipped with the package;
their `model.sample_posterior(y, n, key=...)` samples the posterior with no game solve.
`VAEConfig` and `TrainConfig` are a run's two configuration tables (`load_config`).
"""

from ._checkpoint import RunError
from ._config import ConfigError, TrainConfig, VAEConfig
from ._config_io import config_from_dict, config_to_dict, load_config
from ._data import Windows, check_dataset, dataset_fingerprint, load_windows
from ._empirical import is_box_map, with_box_prior
from ._feature_decoder import FeatureDecoder
from ._likelihood import Batch, GameObservationModel, Prediction, gaussian_nll, observation_model
from ._model import MLP, StructuredVAE, gaussian_kl, moment_matched_prior
from ._multimodal import CueExpert, FusedEncoder, MultiModalVAE
from ._pixel_cnn import PixelCNN
from ._run import TrainedRun, load_run, pretrained

__all__ = [
    "MLP",
    "Batch",
    "ConfigError",
    "CueExpert",
    "FeatureDecoder",
    "FusedEncoder",
    "GameObservationModel",
    "MultiModalVAE",
    "PixelCNN",
    "Prediction",
    "RunError",
    "StructuredVAE",
    "TrainConfig",
    "TrainedRun",
    "VAEConfig",
    "Windows",
    "check_dataset",
    "dataset_fingerprint",
    "config_from_dict",
    "config_to_dict",
    "gaussian_kl",
    "gaussian_nll",
    "is_box_map",
    "load_config",
    "load_run",
    "load_windows",
    "moment_matched_prior",
    "observation_model",
    "pretrained",
    "with_box_prior",
]
