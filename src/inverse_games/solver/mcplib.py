"""Classic complementarity test problems (MCPLIB and relatives) with their starting points.

Each `MCPLIBProblem` is a box-constrained MCP `lower <= z <= upper  _|_  F(z)` in the sign
convention of `solve_mcp` (`z_i = lower_i` needs `F_i >= 0`, `z_i = upper_i` needs
`F_i <= 0`, an interior `z_i` needs `F_i = 0`), which is GAMS's `F(z) =g= 0` paired with a
positive variable. Every formula is written once against an array namespace `xp`
(`f(z, xp)`), so `F(z, theta) = f(z, jax.numpy)` used by the solver and the numpy
version `problem.f(z, np)` used for independent checks cannot drift apart.

Problems (sources in each problem's `reference`):

=========  ==  ==========================================================================
name       n   what it is
=========  ==  ==========================================================================
kojshin    4   Kojima & Shindo (1986) NCP, MCPLIB `kojshin`: a degenerate and a
               nondegenerate solution; the 8 starts of MCPLIB's kojshin.gms
josephy    4   Josephy (1979) NCP, MCPLIB `josephy`: one solution
mathiesen  4   Mathiesen (1987) Walrasian equilibrium, unnormalised prices (a ray of
               solutions); the form this project always tested, *not* MCPLIB's
               normalised `mathinum`/`mathisum`, whose exact GAMS text was not available
nash5      5   Murphy, Sherali & Soyster (1982) 5-firm Cournot oligopoly
nash       10  MCPLIB `nash`: Harker's (1988) 10-firm Cournot oligopoly, data of the GAMS
               model library's NASH (SEQ=269)
billups    1   Billups' 1-D NCP that defeats many solvers from its start x = 0
colvdual   20  KKT system of Colville's second problem in its "Shell dual" form
               (Hock & Schittkowski no. 117), the MCPLIB `colvdual` size
lcp100     100 a seeded random strictly monotone LCP (this project's, not MCPLIB)
=========  ==  ==========================================================================

Not included, because their exact definitions could not be recovered from an available
source (prefer correctness over count): MCPLIB's `powell`, `mathinum`, `mathisum`,
`scarfanum`, `hanskoop`, `bertsekas`, `gafni`, `choi`, `duopoly`, `tobin`, `ehl_kost`.

Starting points: where the MCPLIB/GAMS file's start table was available (kojshin.gms,
runs 1-8) it is reproduced exactly; otherwise the start the source model uses is given
(GAMS level values: `nash` q = 1, `billups` x = 0; Hock-Schittkowski's start for
`colvdual`), and the start labels say where a start comes from. `josephy` reuses the
eight kojshin.gms starts (same family of functions; josephy.gms's own table was not
available).

`PUBLISHED_PATH` is meant to hold published PATH results per (problem, start) from
Dirkse & Ferris (1995) and Billups, Dirkse & Ferris (1997). None of their tables could be
read from the sources available when this module was written (only the papers' opening
pages were reachable), so it is empty rather than filled from memory; add entries as
`PUBLISHED_PATH[(name, start_label)] = {"solved": bool, "iterations": int,
"source": "..."}` only from a source actually read.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import jax.numpy as jnp
import numpy as np

# The problems' formulas and data live in `_mcplib_problems`; all of its names are
# re-exported, so `inverse_games.solver.mcplib.<name>` keeps working for each.
from ._mcplib_problems import (  # noqa: F401
    _JOSEPHY_REF,
    _KOJSHIN_REF,
    _NASH5_BETA,
    _NASH5_C,
    _NASH5_GAMMA,
    _NASH5_L,
    HS117_A,
    HS117_B,
    HS117_C,
    HS117_D,
    HS117_E,
    HS117_F,
    HS117_X,
    HS117_X0,
    KOJSHIN_STARTS,
    KS_DEGENERATE,
    KS_NONDEGENERATE,
    LCP100_M,
    LCP100_Q,
    NASH5_LITERATURE,
    NASH10_BETA,
    NASH10_C,
    NASH10_DBAR,
    NASH10_GAMMA,
    NASH10_L,
    _lcp100_data,
    billups,
    colvdual,
    hs117_constraints,
    hs117_objective,
    is_mathiesen_solution,
    josephy,
    kojima_shindo,
    lcp100,
    mathiesen,
    nash10,
    nash_cournot,
)

__all__ = [
    "KS_DEGENERATE",
    "KS_NONDEGENERATE",
    "NASH5_LITERATURE",
    "PROBLEMS",
    "PUBLISHED_PATH",
    "MCPLIBProblem",
    "billups",
    "colvdual",
    "get",
    "is_mathiesen_solution",
    "josephy",
    "kojima_shindo",
    "lcp100",
    "mathiesen",
    "nash10",
    "nash_cournot",
]

INF = np.inf


@dataclass(frozen=True, eq=False)
class MCPLIBProblem:
    """One complementarity test problem.

    Attributes:
        name: MCPLIB name where it is an MCPLIB problem (`kojshin`, `nash`, ...).
        n: number of variables.
        f: `f(z, xp) -> (n,)` with `xp` an array namespace (`numpy` or `jax.numpy`).
        F: `F(z, theta) -> (n,)` on JAX arrays (`theta` unused, pass `None`); one function
            object per problem, so compiled solvers are cached across starts.
        lower, upper: `(n,)` float64 bounds, `-inf`/`+inf` allowed.
        starts: `((label, z0), ...)` standard starting points, `z0` of shape `(n,)`.
        solutions: known solutions `(n,)` from the literature (empty if none published);
            see `solution_atol` for how accurately they are known.
        solution_atol: absolute accuracy of the published `solutions` (componentwise).
        unique: True if the problem has exactly one solution (then every converged solve
            must return it).
        reference: citation(s) for the formulas, data and starts.
    """

    name: str
    n: int
    f: Callable
    lower: np.ndarray
    upper: np.ndarray
    starts: tuple
    reference: str
    solutions: tuple = ()
    solution_atol: float = 1e-8
    unique: bool = False
    F: Callable = field(init=False, repr=False)

    def __post_init__(self):
        f = self.f

        def F(z, theta):
            return f(z, jnp)

        F.__name__ = f"F_{self.name}"
        F.__qualname__ = F.__name__
        object.__setattr__(self, "F", F)
        for attr in ("lower", "upper"):
            arr = np.asarray(getattr(self, attr), dtype=np.float64)
            if arr.shape != (self.n,):
                raise ValueError(f"{self.name}: {attr} has shape {arr.shape}, not ({self.n},)")
            object.__setattr__(self, attr, arr)
        starts = tuple((str(lbl), np.asarray(z, dtype=np.float64)) for lbl, z in self.starts)
        for lbl, z in starts:
            if z.shape != (self.n,):
                raise ValueError(f"{self.name}: start {lbl!r} has shape {z.shape}")
        object.__setattr__(self, "starts", starts)
        sols = tuple(np.asarray(s, dtype=np.float64) for s in self.solutions)
        object.__setattr__(self, "solutions", sols)

    def f_numpy(self, z) -> np.ndarray:
        """`F(z)` in float64 numpy (for independent checks)."""
        return np.asarray(self.f(np.asarray(z, dtype=np.float64), np), dtype=np.float64)

    def residual(self, z) -> float:
        """Independent float64 natural residual `|z - clip(z - F(z), lower, upper)|_inf`."""
        z = np.asarray(z, dtype=np.float64)
        return float(np.max(np.abs(z - np.clip(z - self.f_numpy(z), self.lower, self.upper))))


def _ncp_bounds(n):
    return np.zeros(n), np.full(n, INF)


# --------------------------------------------------------------------------------------
# The collection
# --------------------------------------------------------------------------------------

_NCP4_LO, _NCP4_HI = _ncp_bounds(4)

PROBLEMS: tuple[MCPLIBProblem, ...] = (
    MCPLIBProblem(
        name="kojshin",
        n=4,
        f=kojima_shindo,
        lower=_NCP4_LO,
        upper=_NCP4_HI,
        starts=KOJSHIN_STARTS,
        solutions=(KS_DEGENERATE, KS_NONDEGENERATE),
        solution_atol=1e-15,
        unique=False,
        reference=_KOJSHIN_REF,
    ),
    MCPLIBProblem(
        name="josephy",
        n=4,
        f=josephy,
        lower=_NCP4_LO,
        upper=_NCP4_HI,
        starts=KOJSHIN_STARTS,
        solutions=(KS_DEGENERATE,),
        solution_atol=1e-15,
        unique=False,  # not proven here; the known solution is the one always reported
        reference=_JOSEPHY_REF,
    ),
    MCPLIBProblem(
        name="mathiesen",
        n=4,
        f=mathiesen,
        lower=_NCP4_LO,
        upper=_NCP4_HI,
        # F is undefined at p1 = 0 or p2 = 0: no start at zeros. This project's starts.
        starts=(
            ("tens", np.full(4, 10.0)),
            ("random_a", np.array([2.76, 4.68, 4.10, 0.11])),
            ("random_b", np.array([0.5, 2.0, 7.0, 3.0])),
        ),
        solutions=(np.array([3.0, 6.0, 1.0, 5.0]),),  # one point of the solution ray
        solution_atol=1e-15,
        unique=False,
        reference=(
            "L. Mathiesen, 'An algorithm based on a sequence of linear complementarity "
            "problems applied to a Walrasian equilibrium model: an example', Math. "
            "Programming 37 (1987) 1-18; solution y = 3, p = (6, 1, 5) up to scale as stated "
            "in GAMS EMP library mopec_mathiesen.gms. Unnormalised prices (not MCPLIB's "
            "mathinum/mathisum). Starts: this project's."
        ),
    ),
    MCPLIBProblem(
        name="nash5",
        n=5,
        f=nash_cournot,
        lower=np.zeros(5),
        upper=np.full(5, INF),
        starts=(
            ("ones", np.ones(5)),
            ("tens", np.full(5, 10.0)),
            ("random", np.array([4.30, 0.26, 3.68, 0.96, 4.33])),
        ),
        solutions=(NASH5_LITERATURE,),
        solution_atol=2e-3,  # published to three decimals
        unique=True,
        reference=(
            "F.H. Murphy, H.D. Sherali and A.L. Soyster, 'A mathematical programming "
            "approach for determining oligopolistic market equilibrium', Math. Programming "
            "24 (1982) 92-106, Table 1 (L = 5). Starts: this project's."
        ),
    ),
    MCPLIBProblem(
        name="nash",
        n=10,
        f=nash10,
        lower=np.zeros(10),
        upper=np.full(10, INF),
        starts=(("gams_q1", np.ones(10)),),
        unique=True,
        reference=(
            "P.T. Harker, 'Accelerating the convergence of the diagonalization and "
            "projection algorithms for finite-dimensional variational inequalities', Math. "
            "Programming 41 (1988) 29-59; MCPLIB nash (Dirkse & Ferris 1995); data and start "
            "q = 1 from the GAMS model library NASH (SEQ=269). The solution is unique (the "
            "Cournot best-response aggregate is strictly decreasing); no published values "
            "are reproduced here."
        ),
    ),
    MCPLIBProblem(
        name="billups",
        n=1,
        f=billups,
        lower=np.zeros(1),
        upper=np.full(1, INF),
        starts=(("gams_x0", np.zeros(1)),),
        solutions=(np.array([1.0 + math.sqrt(1.01)]),),
        solution_atol=1e-15,
        unique=True,
        reference=(
            "S.C. Billups, MCPLIB billups.gms (as ported in Pyomo examples/mpec/mcplib/"
            "billups.py from ftp.cs.wisc.edu/pub/mcplib/gams): F(x) = (x-1)^2 - 1.01, x >= 0; "
            "see also Miranda & Fackler's CompEcon demslv09. Start x = 0 (GAMS default level)."
        ),
    ),
    MCPLIBProblem(
        name="colvdual",
        n=20,
        f=colvdual,
        lower=np.zeros(20),
        upper=np.full(20, INF),
        starts=(("hs_x0_u0", np.concatenate([HS117_X0, np.zeros(5)])),),
        # HS publish x* only (7 digits); the multipliers are u* = y* = x*[10:] (Colville's
        # primal solution: the KKT residual there is 3e-5, the rounding of x*).
        solutions=(np.concatenate([HS117_X, HS117_X[10:]]),),
        solution_atol=1e-4,
        unique=False,
        reference=(
            "A.R. Colville, 'A comparative study on nonlinear programming codes', IBM NY "
            "Sci. Center Report 320-2949 (1968), problem 2 (dual); W. Hock and K. "
            "Schittkowski, 'Test examples for nonlinear programming codes', LNEMS 187 "
            "(1981), problem 117 (data, start x0 and solution x*, f* = 32.348679); MCPLIB "
            "colvdual (Dirkse & Ferris 1995) is this KKT system (n = 20). Start: HS's x0 "
            "with multipliers 0 (MCPLIB's colvdual.gms start table was not available)."
        ),
    ),
    MCPLIBProblem(
        name="lcp100",
        n=100,
        f=lcp100,
        lower=np.zeros(100),
        upper=np.full(100, INF),
        starts=(("zeros", np.zeros(100)), ("ones", np.ones(100))),
        unique=True,
        reference="This project's seeded random strictly monotone LCP (see `lcp100`).",
    ),
)

_BY_NAME = {p.name: p for p in PROBLEMS}


def get(name: str) -> MCPLIBProblem:
    """The problem called `name` (KeyError listing the names otherwise)."""
    try:
        return _BY_NAME[name]
    except KeyError:
        raise KeyError(f"no problem {name!r}; have {sorted(_BY_NAME)}") from None


# Published PATH results keyed by (problem name, start label): see the module docstring.
# Left empty on purpose: no table of Dirkse & Ferris (1995) or Billups, Dirkse & Ferris
# (1997) could be read from an available source.
PUBLISHED_PATH: dict[tuple[str, str], dict] = {}


# (problem, start) pairs that the default `SemismoothNewton` (DenseStructure, float64) does
# not solve, with the reason (measured; bench/mcplib.py prints them). The tests mark them
# as strict expected failures: a pair that starts passing fails its test, so this stays true.
KNOWN_FAILURES = {
    ("colvdual", "hs_x0_u0"): "ill-conditioned KKT system of HS 117 (condition about 1e4), "
    "iterates far outside the box in the global phase; residual still about 10 after 1000 "
    "iterations, with the smoothing or the proximal fallback alike",
}
