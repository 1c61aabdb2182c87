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

__all__ = [
    "STEP_SOLVER",
    "AbstractPlanner",
    "Belief",
    "EpisodeBatch",
    "GameCarry",
    "GroundTruth",
    "History",
    "Plan",
    "simulate",
    "solve_plan",
]
