"""Games: generalised Nash problems, dynamics and open-loop trajectory games."""

from ._contingency import ContingencyGame, ContingencyParams
from ._dynamics import AbstractDynamics, Bicycle, DoubleIntegrator, FunctionDynamics, Unicycle
from ._gnep import GNEP, GNEPSolution, solve_gnep, solve_gnep_batch
from ._helpers import halfspace, smooth_max
from ._params import AbstractParamSpec, ParamSpec
from ._solve import GameSolution, shift_warm_start, solve_game, solve_games
from ._stagewise import StagewiseStructure
from ._trajectory_game import Player, Trajectory, TrajectoryGame

__all__ = [
    "GNEP",
    "AbstractDynamics",
    "AbstractParamSpec",
    "Bicycle",
    "ContingencyGame",
    "ContingencyParams",
    "DoubleIntegrator",
    "FunctionDynamics",
    "GNEPSolution",
    "GameSolution",
    "ParamSpec",
    "Player",
    "StagewiseStructure",
    "Trajectory",
    "TrajectoryGame",
    "Unicycle",
    "halfspace",
    "shift_warm_start",
    "smooth_max",
    "solve_game",
    "solve_games",
    "solve_gnep",
    "solve_gnep_batch",
]
