"""Planning with a belief (the paper's section "Uncertainty-Aware Motion Planning").

- `BPinE`: posterior samples clustered by `kmeans` into hypotheses of a contingency game
  (`inverse_games.games.ContingencyGame`).
- `ExactBPinE`: B-PinE with the exact belief (true prior, game likelihood, filtered on
  a grid of goals, `GridBelief`): what remains of its failures is the planner's.
- `BMAP`: the heaviest cluster's mean in the ordinary game.
- `StaticPrior` (St-BP): one sample of the learned prior for the whole episode.
- `MaximumLikelihood` (R-MLE, BP-MLE): online maximum-likelihood inverse game by
  projected gradient descent through the solver.
- The oracle `inverse_games.simulation.GroundTruth` (GT) completes the paper's set.
"""

from ..scenarios import flat_params  # re-exported: where planners' users met it first
from ._belief import BeliefCarry, BPinE
from ._clusters import BeliefModel, BeliefSettings
from ._exact import ExactBPinE, ExactCarry, GridBelief
from ._kmeans import Clusters, kmeans, medoids
from ._mle import MaximumLikelihood, MLECarry, MLEConfig, window_loss
from ._perception import AbstractPerception, CameraPerception
from ._point import BMAP, StaticPrior
from ._solver import PLAN_SOLVER

__all__ = [
    "AbstractPerception",
    "CameraPerception",
    "BMAP",
    "BPinE",
    "BeliefCarry",
    "BeliefModel",
    "BeliefSettings",
    "Clusters",
    "ExactBPinE",
    "ExactCarry",
    "GridBelief",
    "MLECarry",
    "MLEConfig",
    "MaximumLikelihood",
    "PLAN_SOLVER",
    "StaticPrior",
    "flat_params",
    "kmeans",
    "medoids",
    "window_loss",
]
