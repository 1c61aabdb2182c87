"""The solve as a differentiable primitive: tangents by the implicit function theorem.

`_solve` (one problem, `iterate`) and `_solve_batch` (the work queue, `iterate_queue`)
are `eqx.filter_custom_jvp` functions returning plain arrays (`_wrap` makes an
`MCPSolution` of them); their JVPs never differentiate the iterations but solve the
linearised complementarity conditions at the solution (`ift_masks`, `_ift_tangent`),
zero for failed solves. `_valid` is the traced counterpart of `solve_mcp`'s eager input
checks: invalid input becomes `RESULTS.invalid_input`, not an error.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jaxtyping import Array

from ._iterate import iterate
from ._queue import iterate_queue
from ._solution import RESULTS, MCPSolution

# Iterative-refinement sweeps in the implicit-function linear solves. The KKT elimination
# perturbs rows of active constraints by sqrt(eps) relative to their scale (see
# `KKTStructure.operator`); each sweep gains about sqrt(eps), three reach working precision.
_IFT_REFINEMENT = 3


def _float_leaves(tree):
    out = []
    for x in jax.tree_util.tree_leaves(tree):
        dtype = getattr(x, "dtype", None)
        if dtype is None and isinstance(x, float):
            dtype = np.dtype(float)
        if dtype is not None and jnp.issubdtype(dtype, jnp.inexact):
            out.append(x)
    return out


def _valid(theta, lower, upper, z0) -> Array:
    ok = jnp.all(lower <= upper) & ~jnp.any(jnp.isposinf(lower)) & ~jnp.any(jnp.isneginf(upper))
    ok = ok & jnp.all(jnp.isfinite(z0))
    for leaf in _float_leaves(theta):
        ok = ok & jnp.all(jnp.isfinite(leaf))
    return ok


@eqx.filter_custom_jvp
def _solve(fn, theta, *, lower, upper, z0, solver, structure, accept):
    # Returns plain arrays (custom_jvp outputs must be JAX types); see `_wrap`.
    valid = _valid(theta, lower, upper, z0)
    sol = iterate(fn, theta, lower, upper, z0, valid, solver, structure, accept)
    return sol.z, sol.result._value, sol.residual, sol.iterations


def _wrap(out) -> MCPSolution:
    z, code, res, its = out
    # An EnumerationItem is a pytree with one leaf, its integer code.
    result = jax.tree_util.tree_unflatten(jax.tree_util.tree_structure(RESULTS.successful), [code])
    return MCPSolution(z=z, result=result, residual=res, iterations=its)


def ift_masks(z, f, lower, upper, tol):
    """Which components stay fixed at a bound when the parameters move.

    Strongly active components (at a bound, `F` pointing outward) are fixed; inactive ones
    (`F = 0` strictly inside) are solved for. Weakly active ones (at a bound with `F = 0`
    within `tol`) are treated as fixed: the derivative returned is the one-sided
    derivative for perturbations that keep the bound active, the convention of
    ParametricMCPs.jl.
    """
    fixed_l = (z - lower) <= jnp.maximum(f, tol)
    fixed_u = (upper - z) <= jnp.maximum(-f, tol)
    fixed = fixed_l | fixed_u
    alpha = fixed.astype(z.dtype)
    return alpha, 1.0 - alpha


def _ift_tangent(fn, theta, t_fn, t_theta, z, converged, lower, upper, solver, structure):
    """Tangent of the solution by the implicit function theorem (one problem).

    Solves `(diag(a) + diag(b) dF/dz) dz = -b * dF/dtheta . t` at the solution, with the
    masks of `ift_masks`. Linear in the tangents and transposable (reverse mode runs the
    transposed solve with the same factorisation).
    """
    tol = solver.tolerance(z.dtype)

    # dF = dF/d(fn, theta) . (t_fn, t_theta) at the solution: the only place the tangents
    # enter, linearly.
    def f_of(fn_, theta_):
        return fn_(z, theta_)

    # A failed solve must give a zero tangent in forward AND reverse mode. Reverse mode
    # runs these steps backwards, so the input tangents are masked too (otherwise a zero
    # cotangent meets 0 * NaN in dF/dtheta at a NaN theta), and the operator is built from
    # a sanitised Jacobian (an identity for failed solves, never NaN factors).
    def mask(t):
        return jnp.where(converged, t, 0.0) if eqx.is_inexact_array(t) else t

    t_fn, t_theta = jax.tree_util.tree_map(mask, (t_fn, t_theta))
    _, dF = eqx.filter_jvp(f_of, (fn, theta), (t_fn, t_theta))
    dF = jnp.where(converged, dF, 0.0)

    f_star = fn(z, theta)
    alpha, beta = ift_masks(z, f_star, lower, upper, tol)
    alpha = jnp.where(converged, alpha, 1.0)
    beta = jnp.where(converged, beta, 0.0)
    jac = structure.linearise(fn, z, theta)
    jac = jax.tree_util.tree_map(lambda a: jnp.where(converged, a, 0.0), jac)
    op = structure.operator(jac, alpha, beta)

    def matvec(v):
        return op.matvec(v)

    def solve(_, b):
        return op.refined_solve(b, _IFT_REFINEMENT)

    def transpose_solve(_, b):
        return op.refined_solve_transpose(b, _IFT_REFINEMENT)

    rhs = -beta * dF
    dz = lax.custom_linear_solve(matvec, rhs, solve, transpose_solve)
    return jnp.where(converged, dz, 0.0)


def _tangent_out(out, dz):
    float0 = jax.dtypes.float0
    return (
        dz,
        np.zeros(np.shape(out[1]), dtype=float0),
        jnp.zeros_like(out[2]),
        np.zeros(np.shape(out[3]), dtype=float0),
    )


@_solve.def_jvp
def _solve_jvp(primals, tangents, *, lower, upper, z0, solver, structure, accept):
    fn, theta = primals
    t_fn, t_theta = tangents
    out = _solve(
        fn,
        theta,
        lower=lower,
        upper=upper,
        z0=z0,
        solver=solver,
        structure=structure,
        accept=accept,
    )
    z = lax.stop_gradient(out[0])
    converged = out[1] == RESULTS.successful._value
    dz = _ift_tangent(fn, theta, t_fn, t_theta, z, converged, lower, upper, solver, structure)
    return out, _tangent_out(out, dz)


@eqx.filter_custom_jvp
def _solve_batch(fn, thetas, *, lower, upper, z0s, solver, structure, slots, accept):
    valids = jax.vmap(lambda th, z0: _valid(th, lower, upper, z0))(thetas, z0s)
    sol = iterate_queue(
        fn, thetas, lower, upper, z0s, valids, solver, structure, slots, accept=accept
    )
    return sol.z, sol.result._value, sol.residual, sol.iterations


@_solve_batch.def_jvp
def _solve_batch_jvp(primals, tangents, *, lower, upper, z0s, solver, structure, slots, accept):
    fn, thetas = primals
    t_fn, t_thetas = tangents
    out = _solve_batch(
        fn,
        thetas,
        lower=lower,
        upper=upper,
        z0s=z0s,
        solver=solver,
        structure=structure,
        slots=slots,
        accept=accept,
    )
    z = lax.stop_gradient(out[0])
    converged = out[1] == RESULTS.successful._value
    tangent = jax.vmap(_ift_tangent, in_axes=(None, 0, None, 0, 0, 0, None, None, None, None))
    dz = tangent(fn, thetas, t_fn, t_thetas, z, converged, lower, upper, solver, structure)
    return out, _tangent_out(out, dz)
