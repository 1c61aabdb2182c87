"""Tests of `solve_mcp` on bad input and at its limits: invalid arguments (concrete and
traced), a function that is not finite at the start or along the way, and the iteration
and tolerance settings. (Accuracy on literature problems: test_mcp.py.)
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _mcp_helpers import (  # noqa: E402
    INF,
    JOSEPHY,
    KOJIMA_SHINDO,
    MATHIESEN,
    NCP_HI,
    NCP_LO,
    np_residual,
    solve_jit,
)

from inverse_games import RESULTS, KKTStructure, SemismoothNewton, solve_mcp
from inverse_games.solver.mcplib import (
    josephy,
    kojima_shindo,
)

# --------------------------------------------------------------------------------------
# Invalid input
# --------------------------------------------------------------------------------------


def _simple_F(z, theta):
    return z - theta


_LO4, _HI4 = np.zeros(4), np.ones(4)


def _solve_simple(**kw):
    args = dict(lower=_LO4, upper=_HI4, theta=np.full(4, 0.5), z0=np.zeros(4))
    args.update(kw)
    return solve_mcp(_simple_F, **args)


simple_jit = jax.jit(lambda lo, up: _solve_simple(lower=lo, upper=up))


def test_simple_problem_is_solved():
    """The problem used for the error tests is itself fine (traced bounds)."""
    sol = simple_jit(_LO4, _HI4)
    assert bool(sol.converged)
    np.testing.assert_allclose(np.asarray(sol.z), 0.5, atol=1e-12)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (dict(lower=np.array([0.0, 2.0, 0.0, 0.0])), r"lower > upper .* first at 1"),
        (dict(lower=np.zeros(3)), r"lower has shape \(3,\), expected \(4,\)"),
        (dict(upper=np.ones(5)), r"upper has shape \(5,\), expected \(4,\)"),
        (dict(upper=np.ones((4, 1))), r"upper has shape \(4, 1\)"),
        (dict(z0=np.zeros((4, 1))), r"z0 must be a 1-D array"),
        (dict(z0=np.zeros(3)), r"z0 has shape \(3,\), but lower and upper have shape \(4,\)"),
        (dict(z0=np.array([0.0, np.nan, 0.0, 0.0])), r"z0 contains NaN or inf"),
        (dict(z0=np.array([0.0, np.inf, 0.0, 0.0])), r"z0 contains NaN or inf"),
        (dict(theta=np.array([0.5, 0.5, np.nan, 0.5])), r"theta contain NaN or inf"),
        (dict(theta=np.array([0.5, -np.inf, 0.5, 0.5])), r"theta contain NaN or inf"),
        (dict(lower=np.array([0.0, np.nan, 0.0, 0.0])), r"lower/upper contain NaN"),
        (dict(lower=np.array([0.0, INF, 0.0, 0.0]), upper=np.full(4, INF)), r"\+inf"),
    ],
    ids=[
        "lower>upper",
        "lower-shape",
        "upper-shape",
        "upper-2d",
        "z0-2d",
        "z0-vs-bounds",
        "z0-nan",
        "z0-inf",
        "theta-nan",
        "theta-inf",
        "lower-nan",
        "lower-plus-inf",
    ],
)
def test_bad_input_raises(kwargs, match):
    with pytest.raises(ValueError, match=match):
        _solve_simple(**kwargs)


def test_nan_in_theta_pytree_leaf_raises():
    def F(z, theta):
        return z - theta["a"] * theta["b"]

    theta = {"a": np.full(4, 0.5), "b": np.array([1.0, 1.0, np.nan, 1.0])}
    with pytest.raises(ValueError, match=r"theta contain NaN or inf"):
        solve_mcp(F, lower=_LO4, upper=_HI4, theta=theta, z0=np.zeros(4))


def test_F_with_wrong_output_shape_raises():
    with pytest.raises(ValueError, match=r"F\(z, theta\) must return shape \(4,\), got \(3,\)"):
        solve_mcp(lambda z, th: z[:3] - th[:3], lower=_LO4, upper=_HI4, theta=_HI4, z0=_LO4)
    with pytest.raises(ValueError, match=r"F\(z, theta\) must return shape \(4,\)"):
        solve_mcp(lambda z, th: (z, z), lower=_LO4, upper=_HI4, theta=_HI4, z0=_LO4)


def test_mismatched_structure_or_wrong_option_types_raise():
    kkt = KKTStructure(primal_owner=(0, 1), dual_owner=(0,))  # 3 variables, MCP has 4
    with pytest.raises(ValueError, match=r"KKTStructure describes 2 primal .* 1 multipliers"):
        _solve_simple(structure=kkt)
    with pytest.raises(ValueError, match=r"dual_owner"):
        KKTStructure(primal_owner=(0, 1), dual_owner=(-2,))
    with pytest.raises(TypeError, match=r"solver must be a SemismoothNewton"):
        _solve_simple(solver="newton")
    with pytest.raises(TypeError, match=r"structure must be an AbstractStructure"):
        _solve_simple(structure="dense")


def test_traced_bounds_lower_above_upper_gives_invalid_input():
    lo = np.zeros(4)
    lo[2] = 2.0
    sol = simple_jit(lo, _HI4)
    assert not bool(sol.converged)
    assert sol.result == RESULTS.invalid_input
    # NaN and +inf lower bounds, -inf upper bound: also invalid, not converged.
    for lo, up in (
        (np.array([0.0, np.nan, 0.0, 0.0]), _HI4),
        (np.array([0.0, INF, 0.0, 0.0]), np.full(4, INF)),
        (_LO4, np.array([1.0, 1.0, -INF, 1.0])),
    ):
        sol = simple_jit(lo, up)
        assert sol.result == RESULTS.invalid_input, (lo, up)


# --------------------------------------------------------------------------------------
# F producing NaN / inf
# --------------------------------------------------------------------------------------


def test_F_undefined_at_start_gives_nonfinite():
    """Mathiesen at z0 = 0 divides 0/0: reported as nonfinite, never as converged."""
    sol = solve_jit(MATHIESEN, NCP_LO, NCP_HI, np.zeros(4))
    assert not bool(sol.converged)
    assert sol.result == RESULTS.nonfinite
    assert not np.isfinite(float(sol.residual))


def _probe_record():
    hits = []

    def record(flag):
        hits.append(bool(flag))

    return hits, record


def test_nan_trial_point_is_rejected_and_solve_recovers():
    """F = log z (z free): the full Newton step from z0 = 5 lands at z < 0, where F is NaN.

    With `KKTStructure` and no multipliers the Newton step is the plain one (no
    Levenberg-Marquardt damping), so the first trial point is 5 - 5 log 5 < 0. The line
    search must reject it and the solve still converge to z = 1.
    """
    hits, record = _probe_record()

    def F(z, theta):
        jax.debug.callback(record, jnp.any(z < 0))
        return jnp.log(z)

    sol = solve_mcp(
        F,
        lower=np.array([-INF]),
        upper=np.array([INF]),
        z0=np.array([5.0]),
        structure=KKTStructure(primal_owner=(0,), dual_owner=()),
    )
    assert any(hits)  # a NaN trial point really occurred
    assert bool(sol.converged), sol.result
    np.testing.assert_allclose(np.asarray(sol.z), [1.0], atol=1e-10)


def test_F_with_nan_region_and_no_solution_is_not_converged():
    """F = sqrt(z) + 1 >= 1 on z >= 0 and NaN for z < 0, z free: there is no solution."""
    hits, record = _probe_record()

    def F(z, theta):
        jax.debug.callback(record, jnp.any(z < 0))
        return jnp.sqrt(z) + 1.0

    sol = solve_mcp(F, lower=np.array([-INF]), upper=np.array([INF]), z0=np.array([1.0]))
    assert any(hits)  # the NaN region was probed
    assert not bool(sol.converged)
    assert sol.result in (RESULTS.line_search_failed, RESULTS.max_iterations_reached)
    assert np.all(np.isfinite(np.asarray(sol.z)))
    assert float(sol.residual) >= 1.0 - 1e-6  # |F| >= 1 everywhere it is defined


def test_F_nan_everywhere_is_nonfinite_under_jit():
    def F(z, theta):
        return jnp.log(-1.0 - z**2) * theta

    sol = jax.jit(lambda th: solve_mcp(F, lower=_LO4, upper=_HI4, theta=th, z0=np.zeros(4)))(
        jnp.ones(4)
    )
    assert not bool(sol.converged)
    assert sol.result == RESULTS.nonfinite


# --------------------------------------------------------------------------------------
# Iteration limits
# --------------------------------------------------------------------------------------


def test_max_iterations_one_reports_max_iterations_reached():
    full = solve_jit(KOJIMA_SHINDO, NCP_LO, NCP_HI, np.zeros(4))
    assert bool(full.converged) and int(full.iterations) > 1
    one = SemismoothNewton(max_iterations=1)
    sol = solve_jit(KOJIMA_SHINDO, NCP_LO, NCP_HI, np.zeros(4), solver=one)
    assert sol.result == RESULTS.max_iterations_reached
    assert not bool(sol.converged)
    assert int(sol.iterations) == 1
    z = np.asarray(sol.z)
    assert np_residual(z, kojima_shindo(z, np), np.zeros(4), np.full(4, INF)) > 1e-3


def test_max_iterations_zero_returns_start():
    zero = SemismoothNewton(max_iterations=0)
    sol = solve_jit(KOJIMA_SHINDO, NCP_LO, NCP_HI, np.ones(4), solver=zero)
    assert sol.result == RESULTS.max_iterations_reached
    assert not bool(sol.converged)
    assert int(sol.iterations) == 0
    np.testing.assert_array_equal(np.asarray(sol.z), np.ones(4))


def test_looser_atol_stops_earlier_but_within_tolerance():
    tens = np.full(4, 10.0)
    tight = solve_jit(JOSEPHY, NCP_LO, NCP_HI, tens)
    loose = solve_jit(JOSEPHY, NCP_LO, NCP_HI, tens, solver=SemismoothNewton(atol=1e-3))
    assert bool(loose.converged)
    assert int(loose.iterations) < int(tight.iterations)
    z = np.asarray(loose.z)
    assert np_residual(z, josephy(z, np), np.zeros(4), np.full(4, INF)) <= 1e-3


@pytest.mark.parametrize(
    "kwargs",
    [dict(atol=0.0), dict(max_iterations=-1), dict(shrink=1.0), dict(armijo=0.6)],
)
def test_bad_solver_configuration_raises(kwargs):
    with pytest.raises(ValueError):
        SemismoothNewton(**kwargs)
