"""Receding-horizon game-play simulation: many episodes in lockstep, pluggable planners."""

from ._planner import (
    STEP_SOLVER,
    AbstractPlanner,
    Belief,
    GameCarry,
    GroundTruth,
    History,
    Plan,
    solve_plan,
)
from ._simulate import EpisodeBatch, simulate
from ._tracking import PIDTracking

__all__ = [
    "STEP_SOLVER",
    "AbstractPlanner",
    "Belief",
    "EpisodeBatch",
    "GameCarry",
    "GroundTruth",
    "History",
    "PIDTracking",
    "Plan",
    "simulate",
    "solve_plan",
]
