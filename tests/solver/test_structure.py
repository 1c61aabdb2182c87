"""The KKT elimination solves exactly what a dense solve does, however G is scaled."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from inverse_games import KKTStructure
from inverse_games.solver._structure import _KKTJac

NX, M = 6, 5
PRIMAL_OWNER = (0, 0, 0, 1, 1, 1)
DUAL_OWNER = (0, 0, 1, 1, -1)


def dense_matrix(jac, alpha, beta, own):
    # The full generalised Jacobian diag(a) + diag(b) J with J = [[Jxx, -(G*own)^T], [G, 0]].
    j = np.zeros((NX + M, NX + M))
    j[:NX, :NX] = jac.jxx
    j[:NX, NX:] = -(jac.g * own).T
    j[NX:, :NX] = jac.g
    return np.diag(alpha) + beta[:, None] * j


@pytest.mark.parametrize("dtype,tol", [(np.float64, 1e-10), (np.float32, 2e-4)])
@pytest.mark.parametrize("g_scale", [1e-4, 1e-2, 1.0, 1e3])
@pytest.mark.parametrize(
    "primal_owner,dual_owner",
    [
        (PRIMAL_OWNER, DUAL_OWNER),
        ((1, 0, 1, 0, 0, 1), (-1, 1, 0, 1, 0)),  # interleaved players, shared row first
    ],
)
def test_condensed_solve_matches_dense(dtype, tol, g_scale, primal_owner, dual_owner):
    rng = np.random.default_rng(0)
    a = rng.normal(size=(NX, NX))
    jxx = a @ a.T + NX * np.eye(NX)  # well posed primal block
    g = g_scale * rng.normal(size=(M, NX))
    jac = _KKTJac(jxx=jnp.asarray(jxx, dtype), g=jnp.asarray(g, dtype))
    # Implicit-function masks: x rows free but one fixed; multipliers 0,1,4 active, 2,3 not.
    alpha = np.array([0, 0, 1, 0, 0, 0, 0, 0, 1, 1, 0], dtype=float)
    beta = 1.0 - alpha
    structure = KKTStructure(primal_owner, dual_owner)
    op = structure.operator(jac, jnp.asarray(alpha, dtype), jnp.asarray(beta, dtype))
    dense = dense_matrix(jac, alpha, beta, structure.own).astype(np.float64)
    b = rng.normal(size=NX + M)
    x_ref = np.linalg.solve(dense, b)
    x = np.asarray(op.refined_solve(jnp.asarray(b, dtype), 3), dtype=np.float64)
    assert np.linalg.norm(x - x_ref) <= tol * np.linalg.norm(x_ref)
    xt_ref = np.linalg.solve(dense.T, b)
    xt = np.asarray(op.refined_solve_transpose(jnp.asarray(b, dtype), 3), dtype=np.float64)
    assert np.linalg.norm(xt - xt_ref) <= tol * np.linalg.norm(xt_ref)
    # matvec / rmatvec are the exact operator.
    v = rng.normal(size=NX + M)
    np.testing.assert_allclose(
        np.asarray(op.matvec(jnp.asarray(v, dtype))), dense @ v, rtol=1e-5, atol=1e-5 * g_scale
    )
    np.testing.assert_allclose(
        np.asarray(op.rmatvec(jnp.asarray(v, dtype))),
        dense.T @ v,
        rtol=1e-5,
        atol=1e-5 * max(g_scale, 1.0),
    )


def test_gradient_accurate_with_badly_scaled_constraints():
    # A small-gradient active constraint (multiplier 25) made the implicit gradient wrong
    # when the elimination floor was absolute.
    from inverse_games import solve_mcp

    s = 1e-2  # constraint scale

    def F(z, th):
        x, lam = z[:2], z[2:]
        grad = jnp.array([x[0] - th[0], x[1] - th[1]]) - lam[0] * s * jnp.array([-1.0, -1.0])
        g = s * (1.0 - x[0] - x[1])
        return jnp.concatenate([grad, g[None]])

    lower = jnp.array([-jnp.inf, -jnp.inf, 0.0])
    upper = jnp.full(3, jnp.inf)
    st = KKTStructure((0, 0), (0,))

    def solve(th):
        return solve_mcp(F, lower=lower, upper=upper, theta=th, z0=jnp.zeros(3), structure=st)

    def loss(th):
        z = solve(th).z
        return z[0] + 3 * z[1] + z[2]

    th = jnp.array([0.9, 0.6])  # constraint x0 + x1 <= 1 active
    assert bool(solve(th).converged)
    g = jax.grad(loss)(th)
    # Closed form: x = th - (sum(th) - 1)/2, lam = (sum(th) - 1) / (2 s).
    exact = np.array([1 - 0.5 - 1.5 + 1 / (2 * s), -0.5 + 3 - 1.5 + 1 / (2 * s)])
    np.testing.assert_allclose(np.asarray(g), exact, rtol=1e-8)
