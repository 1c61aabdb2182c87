"""The solver options of the planners' own solves."""

from __future__ import annotations

import dataclasses

from ..simulation import STEP_SOLVER

PLAN_SOLVER = dataclasses.replace(STEP_SOLVER, atol=1e-6)
"""`STEP_SOLVER` stopped at PATH's default tolerance (natural residual 1e-6, the
authors' solver) instead of 1e-8. Why: a planner's solves move a little from their warm
start at every step (a gradient step of R-MLE, a step of the belief), and Newton's last
iteration only takes the residual from about 1e-6 to below 1e-8, which changes nothing a
planner does (the applied control moves by about 1e-6). Measured on 50 intersection
windows after a 1e-3 change of the goal: 2.0 -> 1.0 iterations per solve, 34 -> 21 ms.
The simulator's own solves (the opponent, and GT's shared solve) keep `STEP_SOLVER`."""
