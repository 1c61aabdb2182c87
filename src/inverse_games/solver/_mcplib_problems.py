"""The formulas and data of the MCPLIB-style test problems of `inverse_games.solver.mcplib`.

Each problem's `F` is written once against an array namespace `xp` (`f(z, xp) -> (n,)`,
for `numpy` and `jax.numpy` alike), next to the constants, published solutions,
starting-point tables and citations it needs and the checks that go with its formula
(`is_mathiesen_solution`, the HS117 objective and constraints). `mcplib` assembles them
into `MCPLIBProblem`s (bounds, starts, known solutions) and re-exports every name here.
"""

from __future__ import annotations

import math

import numpy as np

# --------------------------------------------------------------------------------------
# Kojima-Shindo and Josephy
# --------------------------------------------------------------------------------------


def kojima_shindo(x, xp):
    """Kojima & Shindo (1986), MCPLIB `kojshin`: NCP, `(4,) -> (4,)`.

    Two solutions: the degenerate `(sqrt(6)/2, 0, 0, 1/2)` (x3 = F3 = 0) and the
    nondegenerate `(1, 0, 3, 0)`.
    """
    x1, x2, x3, x4 = x[0], x[1], x[2], x[3]
    return xp.stack(
        [
            3 * x1**2 + 2 * x1 * x2 + 2 * x2**2 + x3 + 3 * x4 - 6,
            2 * x1**2 + x1 + x2**2 + 10 * x3 + 2 * x4 - 2,
            3 * x1**2 + x1 * x2 + 2 * x2**2 + 2 * x3 + 9 * x4 - 9,
            x1**2 + 3 * x2**2 + 2 * x3 + 3 * x4 - 3,
        ]
    )


def josephy(x, xp):
    """Josephy (1979) / MCPLIB `josephy`: NCP, `(4,) -> (4,)`; solution
    `(sqrt(6)/2, 0, 0, 1/2)` (nondegenerate here: F3 = 5 > 0)."""
    x1, x2, x3, x4 = x[0], x[1], x[2], x[3]
    return xp.stack(
        [
            3 * x1**2 + 2 * x1 * x2 + 2 * x2**2 + x3 + 3 * x4 - 6,
            2 * x1**2 + x1 + x2**2 + 3 * x3 + 2 * x4 - 2,
            3 * x1**2 + x1 * x2 + 2 * x2**2 + 2 * x3 + 3 * x4 - 1,
            x1**2 + 3 * x2**2 + 2 * x3 + 3 * x4 - 3,
        ]
    )


KS_DEGENERATE = np.array([math.sqrt(6) / 2, 0.0, 0.0, 0.5])
KS_NONDEGENERATE = np.array([1.0, 0.0, 3.0, 0.0])

# MCPLIB kojshin.gms, `table initpt(J, run)`, runs 1-8 (blank entries are 0).
KOJSHIN_STARTS = (
    ("run1", [0.0, 0.0, 0.0, 0.0]),
    ("run2", [1.0, 1.0, 1.0, 1.0]),
    ("run3", [100.0, 100.0, 100.0, 100.0]),
    ("run4", [1.0, 0.0, 1.0, 0.0]),
    ("run5", [1.0, 0.0, 0.0, 0.0]),
    ("run6", [0.0, 1.0, 1.0, 0.0]),
    ("run7", [0.0, 1.0, 0.0, 1.0]),
    ("run8", [1.25, 0.0, 0.0, 0.5]),
)

_KOJSHIN_REF = (
    "M. Kojima and S. Shindo, 'Extensions of Newton and quasi-Newton methods to systems "
    "of PC^1 equations', J. Oper. Res. Soc. Japan 29 (1986) 352-374; MCPLIB kojshin.gms "
    "(S.P. Dirkse and M.C. Ferris, 'MCPLIB: a collection of nonlinear mixed "
    "complementarity problems', Optim. Methods Softw. 5 (1995) 319-345), starts = its "
    "initpt table, runs 1-8."
)
_JOSEPHY_REF = (
    "N.H. Josephy, 'Newton's method for generalized equations', Tech. Summary Report "
    "1965, Mathematics Research Center, Univ. of Wisconsin (1979); MCPLIB josephy (Dirkse "
    "& Ferris 1995). Starts: the eight runs of MCPLIB kojshin.gms (josephy.gms's own "
    "table was not available)."
)


# --------------------------------------------------------------------------------------
# Mathiesen
# --------------------------------------------------------------------------------------


def mathiesen(x, xp):
    """Mathiesen (1987) Walrasian equilibrium, `(4,) -> (4,)`, NCP in `z = (y, p1, p2, p3)`.

    One activity `y` with technology (1, -1, -1), a Cobb-Douglas consumer with budget
    shares (0.9, 0.1, 0) and endowment (0, 5, 3). F = (profit loss, excess supplies).
    Prices are homogeneous of degree 0: the solution set is the ray
    `{(3, 6t, t, 5t): t > 0}`; F is undefined at p1 = 0 or p2 = 0.
    """
    y, p1, p2, p3 = x[0], x[1], x[2], x[3]
    income = 5 * p2 + 3 * p3
    return xp.stack([-p1 + p2 + p3, y - 0.9 * income / p1, 5 - y - 0.1 * income / p2, 3 - y])


def is_mathiesen_solution(z, atol=1e-8) -> bool:
    """Membership of the Mathiesen solution ray `{(3, 6t, t, 5t): t > 1e-3}`."""
    z = np.asarray(z, dtype=np.float64)
    t = z[2]
    return bool(
        t > 1e-3 and abs(z[0] - 3.0) < atol and np.allclose(z[1:] / t, [6, 1, 5], atol=atol)
    )


# --------------------------------------------------------------------------------------
# Nash-Cournot oligopolies
# --------------------------------------------------------------------------------------

_NASH5_C = np.array([10.0, 8.0, 6.0, 4.0, 2.0])
_NASH5_BETA = np.array([1.2, 1.1, 1.0, 0.9, 0.8])
_NASH5_L = 5.0
_NASH5_GAMMA = 1.1


def nash_cournot(q, xp):
    """Five-firm Cournot oligopoly of Murphy, Sherali & Soyster (1982), `(5,) -> (5,)`.

    Inverse demand `p(Q) = 5000^(1/g) Q^(-1/g)` (g = 1.1), costs
    `c_i q + b_i/(b_i+1) L^(-1/b_i) q^((b_i+1)/b_i)` (L = 5); F_i = marginal cost -
    marginal revenue. Undefined at total output 0.
    """
    total = xp.sum(q)
    price = 5000.0 ** (1 / _NASH5_GAMMA) * total ** (-1 / _NASH5_GAMMA)
    dprice = -price / (_NASH5_GAMMA * total)
    return _NASH5_C + (q / _NASH5_L) ** (1 / _NASH5_BETA) - price - q * dprice


# Murphy, Sherali & Soyster (1982), Table 1 (L = 5), quoted to three decimals.
NASH5_LITERATURE = np.array([36.933, 41.818, 43.707, 42.659, 39.179])

# GAMS model library NASH (SEQ=269), `Table IData(I,*)`, the data of MCPLIB `nash`.
NASH10_C = np.array([5.0, 3.0, 8.0, 5.0, 1.0, 3.0, 7.0, 4.0, 6.0, 3.0])
NASH10_L = np.full(10, 10.0)
NASH10_BETA = np.array([1.2, 1.0, 0.9, 0.6, 1.5, 1.0, 0.7, 1.1, 0.95, 0.75])
NASH10_GAMMA = 1.2
NASH10_DBAR = 5000.0


def nash10(q, xp):
    """MCPLIB `nash`: Harker's (1988) 10-firm Cournot oligopoly, `(10,) -> (10,)`.

    Price `p(Q) = (dbar / Q)^(1/gamma)`, firm cost
    `c_i q + beta_i/(1+beta_i) L_i^(1/beta_i) q^((1+beta_i)/beta_i)`, so marginal cost is
    `c_i + (L_i q_i)^(1/beta_i)` (as coded in GAMS NASH and in MCPLIB's AMPL port of
    nash.gms; note it is `(L q)`, not `(q/L)`). F_i = marginal cost - p - q_i p'(Q).
    Undefined at total output 0 and for q_i < 0.
    """
    total = xp.sum(q)
    price = (NASH10_DBAR / total) ** (1 / NASH10_GAMMA)
    dprice = -price / (NASH10_GAMMA * total)
    return NASH10_C + (NASH10_L * q) ** (1 / NASH10_BETA) - price - q * dprice


# --------------------------------------------------------------------------------------
# Billups
# --------------------------------------------------------------------------------------


def billups(x, xp):
    """Billups' NCP (MCPLIB `billups`), `(1,) -> (1,)`: `F(x) = (x - 1)^2 - 1.01`, x >= 0.

    The only solution is `x = 1 + sqrt(1.01)`; from the standard start x = 0 the
    Fischer-Burmeister merit descends towards `x = 1 - sqrt(1.01) < 0` (where F = 0 but
    x is infeasible), a local minimiser of the merit that is not a solution.
    """
    return (x - 1.0) ** 2 - 1.01


# --------------------------------------------------------------------------------------
# Colville's dual (HS117) KKT system
# --------------------------------------------------------------------------------------

# Hock & Schittkowski (1981) problem 117 (Colville no. 2, "Shell dual") data.
HS117_A = np.array(
    [
        [-16.0, 2.0, 0.0, 1.0, 0.0],
        [0.0, -2.0, 0.0, 4.0, 2.0],
        [-3.5, 0.0, 2.0, 0.0, 0.0],
        [0.0, -2.0, 0.0, -4.0, -1.0],
        [0.0, -9.0, -2.0, 1.0, -2.8],
        [2.0, 0.0, -4.0, 0.0, 0.0],
        [-1.0, -1.0, -1.0, -1.0, -1.0],
        [-1.0, -2.0, -3.0, -2.0, -1.0],
        [1.0, 2.0, 3.0, 4.0, 5.0],
        [1.0, 1.0, 1.0, 1.0, 1.0],
    ]
)
HS117_B = np.array([-40.0, -2.0, -0.25, -4.0, -4.0, -1.0, -40.0, -60.0, 5.0, 1.0])
HS117_C = np.array(
    [
        [30.0, -20.0, -10.0, 32.0, -10.0],
        [-20.0, 39.0, -6.0, -31.0, 32.0],
        [-10.0, -6.0, 10.0, -6.0, -10.0],
        [32.0, -31.0, -6.0, 39.0, -20.0],
        [-10.0, 32.0, -10.0, -20.0, 30.0],
    ]
)
HS117_D = np.array([4.0, 8.0, 10.0, 6.0, 2.0])
HS117_E = np.array([-15.0, -27.0, -36.0, -18.0, -12.0])
# Hock & Schittkowski's published solution (7 significant digits) and optimal value.
HS117_X = np.array(
    [
        0.0,
        0.0,
        5.174136,
        0.0,
        3.061093,
        11.83968,
        0.0,
        0.0,
        0.1039071,
        0.0,
        0.2999929,
        0.3334709,
        0.3999910,
        0.4283145,
        0.2239607,
    ]
)
HS117_F = 32.348679
HS117_X0 = np.array([0.001] * 6 + [60.0] + [0.001] * 8)


def hs117_objective(x, xp):
    """HS117 objective `-b.x[:10] + y^T C y + 2 d.y^3`, `y = x[10:]` (scalar)."""
    y = x[10:]
    return -xp.sum(HS117_B * x[:10]) + y @ (HS117_C @ y) + 2 * xp.sum(HS117_D * y**3)


def hs117_constraints(x, xp):
    """HS117 constraints `g_j = 2 (C y)_j + 3 d_j y_j^2 + e_j - (A^T x[:10])_j >= 0`, `(5,)`."""
    y = x[10:]
    return 2 * (HS117_C @ y) + 3 * HS117_D * y**2 + HS117_E - HS117_A.T @ x[:10]


def colvdual(z, xp):
    """KKT system of HS117, `(20,) -> (20,)`, NCP in `z = (x (15), u (5))`.

    `min f(x) s.t. g(x) >= 0, x >= 0` gives `0 <= x _|_ grad f - J_g^T u >= 0` and
    `0 <= u _|_ g(x) >= 0`. With `y = x[10:]` and C symmetric:
    `F_x[:10] = -b + A u`, `F_y = 2 C y + 6 d y^2 - 2 C u - 6 d y u`, `F_u = g(x)`.
    """
    x, u = z[:15], z[15:]
    y = x[10:]
    fx = -HS117_B + HS117_A @ u
    fy = 2 * (HS117_C @ y) + 6 * HS117_D * y**2 - 2 * (HS117_C @ u) - 6 * HS117_D * y * u
    return xp.concatenate([fx, fy, hs117_constraints(x, xp)])


# --------------------------------------------------------------------------------------
# Random strictly monotone LCP
# --------------------------------------------------------------------------------------


def _lcp100_data(n=100, seed=20240611):
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(n, n))
    s = rng.normal(size=(n, n))
    m = a @ a.T / n + (s - s.T) / (2 * math.sqrt(n)) + 0.05 * np.eye(n)
    q = rng.normal(scale=2.0, size=n)
    return m, q


LCP100_M, LCP100_Q = _lcp100_data()


def lcp100(z, xp):
    """Random LCP `0 <= z _|_ M z + q >= 0`, `(100,) -> (100,)`, seeded.

    `M = A A^T / n + (S - S^T) / (2 sqrt(n)) + 0.05 I` with A, S standard normal
    (`numpy.random.default_rng(20240611)`), `q ~ N(0, 4)`: `M + M^T` is positive definite,
    so the solution is unique.
    """
    return LCP100_M @ z + LCP100_Q
