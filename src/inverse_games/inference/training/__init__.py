"""Training a belief (`belief.StructuredVAE`) from unlabelled windows.

`train(dataset, folder, ...)` runs one of two methods, resumably, into a run folder:

- `[train] method = "episodes"` (the default): empirical Bayes over whole episodes, then
  neural posterior estimation. Each training episode's hidden parameters are fitted by
  its closed-loop replay (`fit_episodes`), the prior is deconvolved from those estimates
  (`deconvolve`), and the encoder is fitted to episodes simulated from it
  (`simulate_episode_pairs`, `fit_encoder`).
- `[train] method = "elbo"`: the paper's training, the negative ELBO through the game
  solver (`negative_elbo`), optionally with a local sleep phase (`sleep_loss`).

`refit` (and `refit_run` on a run folder) refits the prior and the encoder of a trained
model by amortised EM with simulated windows (no gradient through the solver).
"""

from ._deconvolve import Deconvolution, deconvolve
from ._elbo import LossTerms, negative_elbo
from ._episodes import EpisodeEstimates, EpisodeTiles, episode_tiles, fit_episodes
from ._fit import FitResult, minibatch_fit
from ._refit import SimulatedPairs, em_prior, fit_encoder, refit, simulate_pairs
from ._refit_run import refit_run
from ._result import RefitResult, TrainResult
from ._simulated import simulate_episode_pairs
from ._sleep import sleep_loss
from ._train import train

__all__ = [
    "Deconvolution",
    "FitResult",
    "RefitResult",
    "TrainResult",
    "minibatch_fit",
    "EpisodeEstimates",
    "EpisodeTiles",
    "LossTerms",
    "SimulatedPairs",
    "deconvolve",
    "em_prior",
    "episode_tiles",
    "fit_encoder",
    "fit_episodes",
    "negative_elbo",
    "refit",
    "refit_run",
    "simulate_episode_pairs",
    "simulate_pairs",
    "sleep_loss",
    "train",
]
