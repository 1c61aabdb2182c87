"""Structured VAEs: learn a belief over hidden game parameters from unlabelled windows.

Encoder `q(c, z | y)`, a prior with `K` learned Gaussian components (or the paper's
`N(0, I)`), decoder `z -> theta` into the scenario's box of hidden parameters, and a
game-informed likelihood (solve the game with `theta`, observe the equilibrium). `train`
fits it through the differentiable solver (optionally with a local sleep phase,
`sleep_loss`); `refit` then refits the prior and the encoder by amortised EM with
simulated windows (no gradient through the solver); `load_run` opens a trained run whose
`model.sample_posterior(y, n, key=...)` samples the posterior with no game solve.
The default training (`[train] method = "episodes"`) fits each training episode's hidden
parameters by its closed-loop replay (`fit_episodes`), deconvolves the prior from them
(`deconvolve`, `with_box_prior`) and fits the encoder to episodes simulated from it
(`simulate_episode_pairs`, `fit_encoder`). `reference_posteriors` computes exact grid
posteriors (true prior x game likelihood) to measure learned ones against
(`energy_distance`, `mode_mass`, `prior_report`).
"""

from ._checkpoint import RunError
from ._config import ConfigError, TrainConfig, VAEConfig
from ._config_io import config_from_dict, load_config
from ._data import Windows, check_dataset, load_windows
from ._deconvolve import deconvolve
from ._elbo import Batch, GameObservationModel, LossTerms, Prediction, gaussian_nll, negative_elbo
from ._empirical import is_box_map, with_box_prior
from ._episodes import EpisodeEstimates, EpisodeTiles, episode_tiles, fit_episodes
from ._feature_decoder import FeatureDecoder, fit_feature_decoder
from ._fit_multimodal import fit_multimodal
from ._metrics import (
    MixtureModes,
    PriorReport,
    energy_distance,
    mean_rmse,
    mixture_modes,
    mode_mass,
    mode_mean_errors,
    prior_report,
)
from ._model import MLP, StructuredVAE, gaussian_kl, moment_matched_prior
from ._multimodal import CueExpert, FusedEncoder, MultiModalVAE
from ._pixel_cnn import PixelCNN
from ._reference import (
    GridPosterior,
    ReferenceCacheError,
    grid_log_likelihood,
    grid_points,
    log_prior_density,
)
from ._reference_cache import ReferencePosteriors, reference_posteriors
from ._refit import SimulatedPairs, em_prior, fit_encoder, refit, simulate_pairs
from ._refit_run import refit_run
from ._run import TrainedRun, load_run, pretrained
from ._simulated import simulate_episode_pairs
from ._sleep import sleep_loss
from ._train import train
from ._train_multimodal import FusionConfig, train_multimodal

__all__ = [
    "CueExpert",
    "FeatureDecoder",
    "FusedEncoder",
    "FusionConfig",
    "MultiModalVAE",
    "PixelCNN",
    "fit_feature_decoder",
    "fit_multimodal",
    "train_multimodal",
    "is_box_map",
    "simulate_episode_pairs",
    "with_box_prior",
    "EpisodeEstimates",
    "EpisodeTiles",
    "deconvolve",
    "episode_tiles",
    "fit_episodes",
    "GridPosterior",
    "MixtureModes",
    "ReferenceCacheError",
    "ReferencePosteriors",
    "energy_distance",
    "grid_log_likelihood",
    "grid_points",
    "log_prior_density",
    "mixture_modes",
    "mean_rmse",
    "mode_mean_errors",
    "moment_matched_prior",
    "prior_report",
    "PriorReport",
    "Prediction",
    "gaussian_nll",
    "mode_mass",
    "reference_posteriors",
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
    "pretrained",
    "train",
    "SimulatedPairs",
    "em_prior",
    "fit_encoder",
    "refit",
    "refit_run",
    "simulate_pairs",
    "sleep_loss",
]
