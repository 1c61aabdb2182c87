"""Tests of `solve_mcp`: literature problems, box-constrained LCPs, dtypes, batching, errors.

Every accuracy check recomputes the natural residual `z - clip(z - F(z), lower, upper)` in
numpy from the problem's own formula and bounds, never trusting the solver's `residual`.
Jitted solvers are module-level functions so each problem compiles once for all its
starting points.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _mcp_helpers import (  # noqa: E402
    INF,
    JOSEPHY,
    KOJIMA_SHINDO,
    MATHIESEN,
    NASH_COURNOT,
    NCP_HI,
    NCP_LO,
    code,
    np_residual,
    solve_jit,
)

from inverse_games import RESULTS, solve_mcp
from inverse_games.solver.mcplib import (
    KS_DEGENERATE,
    KS_NONDEGENERATE,
    josephy,
    kojima_shindo,
    mathiesen,
    nash_cournot,
)
from inverse_games.solver.mcplib import NASH5_LITERATURE as NASH_LITERATURE
from inverse_games.solver.mcplib import is_mathiesen_solution as _is_mathiesen_solution


def _matches_any(solutions, atol):
    def match(z):
        return any(np.allclose(z, s, atol=atol, rtol=0) for s in solutions)

    return match


@dataclass(frozen=True)
class Problem:
    name: str
    f: object  # f(x, xp)
    F: object  # F(z, theta) on jax arrays
    n: int
    starts: tuple
    is_solution: object  # z -> bool: membership of the literature solution set
    lower: np.ndarray = field(default=None)
    upper: np.ndarray = field(default=None)

    def bounds(self):
        lo = np.zeros(self.n) if self.lower is None else self.lower
        hi = np.full(self.n, INF) if self.upper is None else self.upper
        return lo, hi


PROBLEMS = [
    Problem(
        "kojima_shindo",
        kojima_shindo,
        KOJIMA_SHINDO,
        4,
        (
            ("zeros", np.zeros(4)),
            ("ones", np.ones(4)),
            ("tens", np.full(4, 10.0)),
            ("near_nondegenerate", np.array([1.0, 1.0, 3.0, 1.0])),
            ("random", np.array([3.12, 3.88, 3.07, 4.59])),
        ),
        _matches_any([KS_DEGENERATE, KS_NONDEGENERATE], atol=1e-7),
    ),
    Problem(
        "josephy",
        josephy,
        JOSEPHY,
        4,
        (
            ("zeros", np.zeros(4)),
            ("ones", np.ones(4)),
            ("tens", np.full(4, 10.0)),
            ("random", np.array([4.09, 4.57, 3.07, 3.67])),
        ),
        _matches_any([KS_DEGENERATE], atol=1e-8),
    ),
    Problem(
        "mathiesen",
        mathiesen,
        MATHIESEN,
        4,
        # F is undefined at p1 = 0 or p2 = 0, so no start at zeros (see the nonfinite test).
        (
            ("tens", np.full(4, 10.0)),
            ("random_a", np.array([2.76, 4.68, 4.10, 0.11])),
            ("random_b", np.array([0.5, 2.0, 7.0, 3.0])),
        ),
        _is_mathiesen_solution,
    ),
    Problem(
        "nash_cournot",
        nash_cournot,
        NASH_COURNOT,
        5,
        # F is undefined at total output 0, so no start at zeros.
        (
            ("ones", np.ones(5)),
            ("tens", np.full(5, 10.0)),
            ("random", np.array([4.30, 0.26, 3.68, 0.96, 4.33])),
        ),
        _matches_any([NASH_LITERATURE], atol=2e-3),
    ),
]

LITERATURE_CASES = [
    pytest.param(p, z0, id=f"{p.name}-{label}") for p in PROBLEMS for label, z0 in p.starts
]


def test_literature_solutions_satisfy_the_stated_formulas():
    """Guard against transcription errors: the published solutions solve our F."""
    lo, hi = np.zeros(4), np.full(4, INF)
    assert np_residual(KS_DEGENERATE, kojima_shindo(KS_DEGENERATE, np), lo, hi) < 1e-14
    assert np_residual(KS_NONDEGENERATE, kojima_shindo(KS_NONDEGENERATE, np), lo, hi) < 1e-14
    # Degeneracy of the first Kojima-Shindo solution: x3 = 0 and F3 = 0.
    assert abs(kojima_shindo(KS_DEGENERATE, np)[2]) < 1e-14
    assert np_residual(KS_DEGENERATE, josephy(KS_DEGENERATE, np), lo, hi) < 1e-14
    for t in (0.1, 1.0, 7.0):
        z = np.array([3.0, 6 * t, t, 5 * t])
        assert np_residual(z, mathiesen(z, np), lo, hi) < 1e-13
    # Published to three decimals: F there is small relative to the prices (~20).
    f_lit = nash_cournot(NASH_LITERATURE, np)
    assert np.max(np.abs(f_lit)) < 1e-3


@pytest.mark.parametrize(("problem", "z0"), LITERATURE_CASES)
def test_literature_problem(problem, z0):
    lo, hi = problem.bounds()
    sol = solve_jit(problem.F, lo, hi, z0)
    z = np.asarray(sol.z)
    assert bool(sol.converged), sol.result
    assert sol.result == RESULTS.successful
    assert np.all(np.isfinite(z))
    assert np_residual(z, problem.f(z, np), lo, hi) <= 1e-8
    # The reported residual is the residual at the returned point.
    assert abs(float(sol.residual) - np_residual(z, problem.f(z, np), lo, hi)) <= 1e-12
    assert problem.is_solution(z), z


def test_kojima_shindo_reaches_both_solutions():
    """The start set exercises the degenerate and the nondegenerate solution."""
    (problem,) = [p for p in PROBLEMS if p.name == "kojima_shindo"]
    lo, hi = problem.bounds()
    found = set()
    for _, z0 in problem.starts:
        z = np.asarray(solve_jit(problem.F, lo, hi, z0).z)
        if np.allclose(z, KS_DEGENERATE, atol=1e-7):
            found.add("degenerate")
        if np.allclose(z, KS_NONDEGENERATE, atol=1e-7):
            found.add("nondegenerate")
    assert found == {"degenerate", "nondegenerate"}


def test_start_at_solution_takes_no_iterations():
    sol = solve_jit(KOJIMA_SHINDO, NCP_LO, NCP_HI, KS_NONDEGENERATE)
    assert bool(sol.converged)
    assert int(sol.iterations) == 0
    np.testing.assert_array_equal(np.asarray(sol.z), KS_NONDEGENERATE)


# --------------------------------------------------------------------------------------
# Box-constrained linear MCPs against brute-force enumeration of active sets
# --------------------------------------------------------------------------------------


def brute_force_box_lcp(M, q, lower, upper, tol=1e-11):
    """All solutions of MCP(Mz + q, lower, upper) by enumerating the 3^n active sets."""
    n = len(q)
    options = []
    for i in range(n):
        opts = ["inside"]
        if np.isfinite(lower[i]):
            opts.append("lower")
        if np.isfinite(upper[i]):
            opts.append("upper")
        options.append(opts)
    solutions = []
    for states in itertools.product(*options):
        z = np.zeros(n)
        inside = [i for i, s in enumerate(states) if s == "inside"]
        fixed = [i for i, s in enumerate(states) if s != "inside"]
        for i in fixed:
            z[i] = lower[i] if states[i] == "lower" else upper[i]
        if inside:
            rhs = -(q[inside] + M[np.ix_(inside, fixed)] @ z[fixed])
            z[inside] = np.linalg.solve(M[np.ix_(inside, inside)], rhs)
        f = M @ z + q
        ok = all(
            (s == "inside" and lower[i] - tol <= z[i] <= upper[i] + tol)
            or (s == "lower" and f[i] >= -tol)
            or (s == "upper" and f[i] <= tol)
            for i, s in enumerate(states)
        )
        if ok and not any(np.allclose(z, s, atol=1e-9) for s in solutions):
            solutions.append(z)
    return solutions


def box_lcp_instance(seed, n=6):
    """Positive-definite (nonsymmetric) M; bounds: three boxes, lower-only, upper-only, free."""
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(n, n))
    s = rng.normal(size=(n, n))
    M = a @ a.T / n + 0.5 * np.eye(n) + 0.5 * (s - s.T)
    q = rng.normal(scale=3.0, size=n)
    lower = np.array([-1.0, -0.5, -2.0, -1.0, -INF, -INF])[:n]
    upper = np.array([1.0, 0.5, 0.3, INF, 1.0, INF])[:n]
    return M, q, lower, upper


def lcp_F(z, theta):
    M, q = theta
    return M @ z + q


def classify(z, f, lower, upper, tol=1e-6):
    """Kind of each component at a solution: 'lower', 'upper', 'inside' or 'free'."""
    kinds = []
    for zi, fi, lo, hi in zip(z, f, lower, upper, strict=True):
        if np.isinf(lo) and np.isinf(hi):
            kinds.append("free")
        elif abs(zi - lo) <= tol and fi > tol:
            kinds.append("lower")
        elif abs(zi - hi) <= tol and fi < -tol:
            kinds.append("upper")
        elif lo + tol < zi < hi - tol and abs(fi) <= tol:
            kinds.append("inside")
        else:
            kinds.append("degenerate")
    return kinds


BOX_SEEDS = [0, 9, 13, 32, 42]


@pytest.mark.parametrize("seed", BOX_SEEDS)
def test_box_lcp_matches_enumeration(seed):
    M, q, lower, upper = box_lcp_instance(seed)
    assert np.all(np.linalg.eigvalsh(0.5 * (M + M.T)) > 0)  # unique solution
    (z_ref,) = brute_force_box_lcp(M, q, lower, upper)
    kinds = classify(z_ref, M @ z_ref + q, lower, upper)
    # The instance exercises both-sided bounds at both ends and interior components.
    assert {"lower", "upper", "inside", "free"} <= set(kinds), kinds
    two_sided = [
        k
        for k, lo, hi in zip(kinds, lower, upper, strict=True)
        if np.isfinite(lo) and np.isfinite(hi)
    ]
    assert {"lower", "upper"} <= set(two_sided), kinds
    assert "degenerate" not in kinds
    rng = np.random.default_rng(100 + seed)
    for z0 in (np.zeros(6), rng.uniform(-3, 3, size=6)):
        sol = solve_jit(lcp_F, lower, upper, z0, (M, q))
        z = np.asarray(sol.z)
        assert bool(sol.converged), sol.result
        assert np_residual(z, M @ z + q, lower, upper) <= 1e-8
        # Residual <= 1e-8 bounds the error by cond(M) * 1e-8.
        np.testing.assert_allclose(z, z_ref, atol=1e-7, rtol=0)
        assert np.all(z >= lower) and np.all(z <= upper)


# --------------------------------------------------------------------------------------
# float32
# --------------------------------------------------------------------------------------


def test_float32_josephy():
    f32 = np.float32
    sol = solve_jit(JOSEPHY, NCP_LO.astype(f32), NCP_HI.astype(f32), np.ones(4, f32))
    assert sol.z.dtype == jnp.float32
    assert sol.residual.dtype == jnp.float32
    assert bool(sol.converged), sol.result
    assert float(sol.residual) <= 1e-5  # the default float32 tolerance
    z = np.asarray(sol.z, dtype=np.float64)
    assert np_residual(z, josephy(z, np), np.zeros(4), np.full(4, INF)) <= 1e-4
    np.testing.assert_allclose(z, KS_DEGENERATE, atol=1e-4)


def test_float32_box_lcp_with_float64_data():
    """F closes over float64 data; the solve still runs and returns in float32."""
    M, q, lower, upper = box_lcp_instance(BOX_SEEDS[0])
    (z_ref,) = brute_force_box_lcp(M, q, lower, upper)
    f32 = np.float32
    sol = solve_jit(lcp_F, lower.astype(f32), upper.astype(f32), np.zeros(6, f32), (M, q))
    assert sol.z.dtype == jnp.float32
    assert bool(sol.converged), sol.result
    np.testing.assert_allclose(np.asarray(sol.z, np.float64), z_ref, atol=1e-4)


# --------------------------------------------------------------------------------------
# jit and vmap agree with single solves
# --------------------------------------------------------------------------------------

_PAR_RNG = np.random.default_rng(7)
_PAR_A = _PAR_RNG.normal(size=(5, 5))
PAR_M = _PAR_A @ _PAR_A.T / 5 + np.eye(5) + 0.3 * (_PAR_A - _PAR_A.T)
PAR_LOWER = np.array([-1.0, -0.5, 0.0, -INF, -INF])
PAR_UPPER = np.array([1.0, 0.5, INF, 0.7, INF])
PAR_THETAS = _PAR_RNG.normal(scale=2.0, size=(4, 5))
PAR_Z0 = np.zeros(5)


def par_F(z, theta):
    """Strongly monotone nonlinear MCP (M positive definite plus a monotone cubic)."""
    return jnp.asarray(PAR_M) @ z + theta + 0.2 * z**3 + 0.1 * jnp.sin(theta) * z


def par_f_np(z, theta):
    return PAR_M @ z + theta + 0.2 * z**3 + 0.1 * np.sin(theta) * z


def par_single(theta, z0):
    return solve_mcp(par_F, lower=PAR_LOWER, upper=PAR_UPPER, theta=theta, z0=z0)


par_jit = jax.jit(par_single)
par_vmap = jax.jit(jax.vmap(par_single))  # batched theta and z0: one compilation


def _tile(z0):
    return np.tile(z0, (len(PAR_THETAS), 1))


@pytest.fixture(scope="module")
def par_loop():
    """Reference: a Python loop of jitted single solves (one compilation)."""
    return [par_jit(th, PAR_Z0) for th in PAR_THETAS]


def test_loop_reference_is_correct(par_loop):
    for th, sol in zip(PAR_THETAS, par_loop, strict=True):
        z = np.asarray(sol.z)
        assert bool(sol.converged)
        assert np_residual(z, par_f_np(z, th), PAR_LOWER, PAR_UPPER) <= 1e-8
        assert int(sol.iterations) > 1  # a real iteration, not a lucky start
    # The solutions use lower bounds, upper bounds and interior points.
    kinds = set()
    for th, sol in zip(PAR_THETAS, par_loop, strict=True):
        z = np.asarray(sol.z)
        kinds |= set(classify(z, par_f_np(z, th), PAR_LOWER, PAR_UPPER))
    assert {"lower", "upper", "inside", "free"} <= kinds, kinds


def test_eager_equals_jit(par_loop):
    """A call outside any `jax.jit` gives the same answer as the jitted one."""
    sol = par_single(PAR_THETAS[0], PAR_Z0)
    ref = par_loop[0]
    np.testing.assert_allclose(np.asarray(sol.z), np.asarray(ref.z), atol=1e-12, rtol=0)
    assert int(sol.iterations) == int(ref.iterations)
    assert code(sol.result) == code(ref.result)


def test_vmap_equals_loop(par_loop):
    sol = par_vmap(PAR_THETAS, _tile(PAR_Z0))
    assert sol.z.shape == (len(PAR_THETAS), 5)
    assert sol.converged.shape == (len(PAR_THETAS),)
    assert np.all(np.asarray(sol.converged))
    for i, ref in enumerate(par_loop):
        np.testing.assert_allclose(np.asarray(sol.z[i]), np.asarray(ref.z), atol=1e-12, rtol=0)
        assert int(sol.iterations[i]) == int(ref.iterations)
        assert abs(float(sol.residual[i]) - float(ref.residual)) <= 1e-14
    # Members took different numbers of iterations: the batched loop kept finished
    # members frozen while the others went on.
    assert len(set(np.asarray(sol.iterations).tolist())) > 1


def test_vmap_with_one_nan_member(par_loop):
    thetas = np.array(PAR_THETAS)
    thetas[1, 2] = np.nan
    sol = par_vmap(thetas, _tile(PAR_Z0))
    converged = np.asarray(sol.converged)
    assert converged.tolist() == [True, False, True, True]
    assert code(sol.result)[1] == code(RESULTS.invalid_input)
    assert int(sol.iterations[1]) == 0
    for i in (0, 2, 3):
        np.testing.assert_allclose(
            np.asarray(sol.z[i]), np.asarray(par_loop[i].z), atol=1e-12, rtol=0
        )
        assert int(sol.iterations[i]) == int(par_loop[i].iterations)


def test_vmap_over_starting_points(par_loop):
    """Batching z0: every start reaches the (unique) solution of the same problem."""
    thetas = np.tile(PAR_THETAS[0], (len(PAR_THETAS), 1))
    z0s = np.random.default_rng(3).uniform(-2, 2, size=(len(PAR_THETAS), 5))
    sol = par_vmap(thetas, z0s)
    assert np.all(np.asarray(sol.converged))
    for i in range(len(z0s)):
        np.testing.assert_allclose(np.asarray(sol.z[i]), np.asarray(par_loop[0].z), atol=1e-9)
        ref = par_jit(thetas[i], z0s[i])
        assert int(sol.iterations[i]) == int(ref.iterations)


def test_traced_nan_theta_gives_invalid_input():
    th = np.array(PAR_THETAS[0])
    th[0] = np.nan
    sol = par_jit(th, PAR_Z0)
    assert not bool(sol.converged)
    assert sol.result == RESULTS.invalid_input
    assert int(sol.iterations) == 0


def test_traced_nan_z0_gives_invalid_input():
    z0 = np.array(PAR_Z0)
    z0[3] = np.nan
    sol = par_jit(PAR_THETAS[0], z0)
    assert not bool(sol.converged)
    assert sol.result == RESULTS.invalid_input
