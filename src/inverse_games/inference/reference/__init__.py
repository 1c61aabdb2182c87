"""Exact reference posteriors and the metrics that hold a learned belief against them.

`grid_log_likelihood` is the game likelihood of one window on a grid over the hidden
parameters (`grid_points`); with the scenario's true prior (`log_prior_density`) it gives
the exact posterior (`GridPosterior`). `reference_posteriors` computes them for many
windows on one grid, cached on disk and resumable. `energy_distance`, `mode_mass`,
`mixture_modes`, `mode_mean_errors`, `mean_rmse` and `prior_report` compare samples of a
learned posterior or prior with them.
"""

from ._cache import ReferencePosteriors, reference_posteriors
from ._grid import (
    GridPosterior,
    ReferenceCacheError,
    grid_log_likelihood,
    grid_points,
    log_prior_density,
)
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

__all__ = [
    "GridPosterior",
    "MixtureModes",
    "PriorReport",
    "ReferenceCacheError",
    "ReferencePosteriors",
    "energy_distance",
    "grid_log_likelihood",
    "grid_points",
    "log_prior_density",
    "mean_rmse",
    "mixture_modes",
    "mode_mass",
    "mode_mean_errors",
    "prior_report",
    "reference_posteriors",
]
