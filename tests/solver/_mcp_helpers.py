"""Shared by the `solve_mcp` tests: an independent numpy residual, result codes, a jitted
solve, and the literature problems' functions (from `inverse_games.solver.mcplib`)."""

from __future__ import annotations

import equinox as eqx
import numpy as np

from inverse_games import solve_mcp
from inverse_games.solver.mcplib import get as get_problem

INF = np.inf


def np_residual(z, f, lower, upper) -> float:
    """Independent float64 natural residual `|z - clip(z - f, lower, upper)|_inf`."""
    z = np.asarray(z, dtype=np.float64)
    f = np.asarray(f, dtype=np.float64)
    return float(np.max(np.abs(z - np.clip(z - f, lower, upper)), initial=0.0))


def code(result) -> np.ndarray:
    """Integer code of a (possibly batched) `RESULTS` item, for comparisons."""
    return np.asarray(result._value)


@eqx.filter_jit
def solve_jit(F, lower, upper, z0, theta=None, solver=None, structure=None):
    """One compilation per (F, shapes, dtype, solver, structure)."""
    return solve_mcp(
        F, lower=lower, upper=upper, theta=theta, z0=z0, solver=solver, structure=structure
    )


# --------------------------------------------------------------------------------------
# Literature problems. Each F is written once against an array namespace `xp`, so the
# numpy residual uses exactly the formula that the solver sees.
# --------------------------------------------------------------------------------------


# The formulas live in `inverse_games.solver.mcplib` (one definition for the library, these
# tests and tests/solver/test_mcplib.py).
KOJIMA_SHINDO = get_problem("kojshin").F
JOSEPHY = get_problem("josephy").F
MATHIESEN = get_problem("mathiesen").F
NASH_COURNOT = get_problem("nash5").F

NCP_LO, NCP_HI = np.zeros(4), np.full(4, INF)
