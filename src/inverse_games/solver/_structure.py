"""How the solver linearises an MCP and solves with its generalised Jacobian.

Every linear system the solver meets, in the Newton iteration and in implicit
differentiation alike, has the form `H = diag(alpha) + diag(beta) dF/dz` with elementwise
weights `alpha, beta`. A *structure* knows how to build `dF/dz` and how to solve with `H`:

- `DenseStructure` (default) forms the full `n x n` Jacobian; any MCP.
- `KKTStructure` is for the stacked KKT conditions of a Nash game,
  `z = (x, lam)`, `F = (grad_x L(x, lam), g(x))`, `lam >= 0`, where each player's
  stationarity rows are linear in its own multipliers:
  `dF_x/dlam = -(G * own).T` with `G = dg/dx`. The multipliers are eliminated and only an
  `n_x x n_x` system is factorised (for the intersection game 60 instead of 165 unknowns,
  about 20 times fewer flops per factorisation).
"""

from __future__ import annotations

import abc
from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from . import _linalg


def _eps(dtype) -> float:
    return float(np.sqrt(np.finfo(dtype).eps))


class AbstractOperator(eqx.Module):
    """`H = diag(alpha) + diag(beta) J` with solves (after `factor`)."""

    @abc.abstractmethod
    def matvec(self, v: Array) -> Array: ...

    @abc.abstractmethod
    def rmatvec(self, w: Array) -> Array: ...

    @abc.abstractmethod
    def solve(self, b: Array) -> Array:
        """Approximate `H^{-1} b` from the factorisation (no refinement)."""

    @abc.abstractmethod
    def solve_transpose(self, b: Array) -> Array:
        """Approximate `H^{-T} b` from the factorisation (no refinement)."""

    def refined_solve(self, b: Array, steps: int) -> Array:
        x = self.solve(b)
        for _ in range(steps):
            x = x + self.solve(b - self.matvec(x))
        return x

    def refined_solve_transpose(self, b: Array, steps: int) -> Array:
        x = self.solve_transpose(b)
        for _ in range(steps):
            x = x + self.solve_transpose(b - self.rmatvec(x))
        return x


def _check_linalg(mode: str) -> None:
    if mode not in _linalg.MODES:
        raise ValueError(f"structure: linalg must be one of {_linalg.MODES}, got {mode!r}")


class AbstractStructure(eqx.Module):
    """Strategy for linearising `F` and factorising `diag(alpha) + diag(beta) dF/dz`."""

    @abc.abstractmethod
    def check(self, n: int) -> None:
        """Raise (at trace time) if the structure does not fit an MCP of size `n`."""

    @abc.abstractmethod
    def linearise(self, fn: Callable, z: Array, theta) -> eqx.Module:
        """Jacobian information of `z -> fn(z, theta)` at `z`."""

    @abc.abstractmethod
    def operator(self, jac, alpha: Array, beta: Array) -> AbstractOperator:
        """Factorised operator `diag(alpha) + diag(beta) J`."""

    # Newton direction for the Fischer-Burmeister system; structures may override.
    def newton_direction(self, jac, alpha, beta, phi) -> tuple[Array, Array]:
        """Return `(direction, grad)` where `grad = H^T phi` is the merit gradient."""
        op = self.operator(jac, alpha, beta)
        grad = op.rmatvec(phi)
        d = op.refined_solve(-phi, steps=1)
        return d, grad


# --------------------------------------------------------------------------------------
# Dense
# --------------------------------------------------------------------------------------


class _DenseJac(eqx.Module):
    jac: Float[Array, "n n"]


class _DenseOperator(AbstractOperator):
    alpha: Array
    beta: Array
    jac: Array
    lu: tuple
    linalg: str = eqx.field(static=True)

    def matvec(self, v):
        return self.alpha * v + self.beta * (self.jac @ v)

    def rmatvec(self, w):
        return self.alpha * w + self.jac.T @ (self.beta * w)

    def solve(self, b):
        return _linalg.lu_solve(self.lu, b, self.linalg)

    def solve_transpose(self, b):
        return _linalg.lu_solve(self.lu, b, self.linalg, trans=1)


class DenseStructure(AbstractStructure):
    """Full Jacobian by forward-mode autodiff; Levenberg-Marquardt Newton steps.

    The Newton direction solves `(H^T H + mu I) d = -H^T Phi` with
    `mu = min(|Phi|^2, 0.01 max diag(H^T H))` (Yamashita-Fukushima, capped far from the
    solution): close to the Newton step near a nondegenerate solution and still well
    defined, and locally fast, where `H` is singular, as at degenerate solutions.

    Attributes:
        linalg: how vmapped factorisations run: `"batched"` (default: one batched LAPACK
            call) or `"sequential"` (a loop over the batch, for batches sharded over
            several CPU devices, which `solve_mcp_batch(devices=...)` selects; see
            `_linalg`).
    """

    linalg: str = eqx.field(default="batched", static=True, kw_only=True)

    def __check_init__(self):
        _check_linalg(self.linalg)

    def check(self, n: int) -> None:
        return None

    def linearise(self, fn, z, theta):
        return _DenseJac(jax.jacfwd(fn)(z, theta))

    def operator(self, jac, alpha, beta):
        h = alpha[:, None] * jnp.eye(alpha.shape[0], dtype=alpha.dtype) + beta[:, None] * jac.jac
        return _DenseOperator(alpha, beta, jac.jac, _linalg.lu_factor(h, self.linalg), self.linalg)

    def newton_direction(self, jac, alpha, beta, phi):
        n = alpha.shape[0]
        h = alpha[:, None] * jnp.eye(n, dtype=alpha.dtype) + beta[:, None] * jac.jac
        grad = h.T @ phi
        normal = h.T @ h
        # Yamashita-Fukushima mu = |Phi|^2 near the solution, capped far from it at 1% of
        # the largest diagonal of H^T H: an uncapped mu ~ |Phi| turns the step into a
        # tiny gradient step (Kojima-Shindo from 100 (1,1,1,1): 0.5 per iteration, 210
        # iterations; capped, 14).
        cap = 1e-2 * jnp.max(jnp.diagonal(normal))
        mu = jnp.minimum(jnp.sum(phi * phi), cap)
        normal = normal + mu * jnp.eye(n, dtype=alpha.dtype)
        d = -_linalg.cho_solve(normal, grad, self.linalg)
        return d, grad


# --------------------------------------------------------------------------------------
# Stacked KKT systems of Nash games
# --------------------------------------------------------------------------------------


class _KKTJac(eqx.Module):
    jxx: Float[Array, "nx nx"]  # d(stationarity)/dx at fixed multipliers
    g: Float[Array, "m nx"]  # constraint Jacobian dg/dx


class _KKTOperator(AbstractOperator):
    alpha: Array
    beta: Array
    jxx: Array
    g: Array
    g_own: Array  # G * own: the multiplier coupling of the stationarity rows
    alpha_hat: Array  # floored multiplier weights used in the elimination
    lu: tuple
    linalg: str = eqx.field(static=True)

    @property
    def _nx(self):
        return self.jxx.shape[0]

    def _c(self, lam_vec):  # C @ v with C = dF_x/dlam = -(G * own)^T
        return -(self.g_own.T @ lam_vec)

    def _ct(self, x_vec):  # C^T @ v
        return -(self.g_own @ x_vec)

    def matvec(self, v):
        nx = self._nx
        vx, vl = v[:nx], v[nx:]
        ax, al = self.alpha[:nx], self.alpha[nx:]
        bx, bl = self.beta[:nx], self.beta[nx:]
        rx = ax * vx + bx * (self.jxx @ vx + self._c(vl))
        rl = al * vl + bl * (self.g @ vx)
        return jnp.concatenate([rx, rl])

    def rmatvec(self, w):
        nx = self._nx
        wx, wl = w[:nx], w[nx:]
        ax, al = self.alpha[:nx], self.alpha[nx:]
        bx, bl = self.beta[:nx], self.beta[nx:]
        ox = ax * wx + self.jxx.T @ (bx * wx) + self.g.T @ (bl * wl)
        ol = self._ct(bx * wx) + al * wl
        return jnp.concatenate([ox, ol])

    def solve(self, b):
        # Rows of lam: alpha_l dlam + beta_l G dx = b_l  ->  dlam = (b_l - beta_l G dx) / alpha_hat
        nx = self._nx
        b_x, b_l = b[:nx], b[nx:]
        bx, bl = self.beta[:nx], self.beta[nx:]
        rhs = b_x - bx * self._c(b_l / self.alpha_hat)
        dx = _linalg.lu_solve(self.lu, rhs, self.linalg)
        dl = (b_l - bl * (self.g @ dx)) / self.alpha_hat
        return jnp.concatenate([dx, dl])

    def solve_transpose(self, b):
        nx = self._nx
        c_x, c_l = b[:nx], b[nx:]
        bx, bl = self.beta[:nx], self.beta[nx:]
        rhs = c_x - self.g.T @ (bl * c_l / self.alpha_hat)
        wx = _linalg.lu_solve(self.lu, rhs, self.linalg, trans=1)
        wl = (c_l - self._ct(bx * wx)) / self.alpha_hat
        return jnp.concatenate([wx, wl])


class KKTStructure(AbstractStructure):
    """Stacked KKT conditions of an N-player game; eliminates the multipliers.

    Attributes:
        primal_owner: player index of every primal variable, length `n_x`.
        dual_owner: player index of every multiplier, length `m`; `-1` marks a shared
            constraint, whose multiplier enters every player's stationarity rows.
        linalg: how vmapped factorisations run: `"batched"` (default: one batched LAPACK
            call) or `"sequential"` (a loop over the batch, for batches sharded over
            several CPU devices, which `solve_mcp_batch(devices=...)` selects; see
            `_linalg`).

    The MCP must be `z = (x, lam)` with `lam` bounded below by 0 (no upper bound),
    `F_lam = g(x)` independent of `lam`, and stationarity rows
    `F_x[k] = d J_p/dx_k - sum_j own[j, k] lam_j dg_j/dx_k`, `p` the owner of `x_k`;
    `GNEP` builds exactly that.
    """

    primal_owner: tuple[int, ...] = eqx.field(static=True)
    dual_owner: tuple[int, ...] = eqx.field(static=True)
    linalg: str = eqx.field(default="batched", static=True, kw_only=True)

    def __check_init__(self):
        _check_linalg(self.linalg)
        if len(self.primal_owner) == 0:
            raise ValueError("KKTStructure needs at least one primal variable")
        if any(o < 0 for o in self.primal_owner):
            raise ValueError("primal_owner entries must be player indices >= 0")
        if any(o < -1 for o in self.dual_owner):
            raise ValueError("dual_owner entries must be player indices >= 0 or -1 (shared)")

    @property
    def n_primal(self) -> int:
        return len(self.primal_owner)

    @property
    def own(self) -> np.ndarray:
        p = np.asarray(self.primal_owner)[None, :]
        d = np.asarray(self.dual_owner, dtype=int)[:, None]
        return (d == p) | (d == -1)

    def check(self, n: int) -> None:
        if self.n_primal + len(self.dual_owner) != n:
            raise ValueError(
                f"KKTStructure describes {self.n_primal} primal variables and "
                f"{len(self.dual_owner)} multipliers, but the MCP has {n} variables"
            )

    def linearise(self, fn, z, theta):
        nx = self.n_primal
        x, lam = z[:nx], z[nx:]
        jac = jax.jacfwd(lambda x_: fn(jnp.concatenate([x_, lam]), theta))(x)
        return _KKTJac(jxx=jac[:nx], g=jac[nx:])

    def operator(self, jac, alpha, beta):
        nx = self.n_primal
        own = self.own
        al, bl = alpha[nx:], beta[nx:]
        # Multiplier rows with a tiny weight alpha (active constraints) are eliminated with
        # alpha floored at eps_j = sqrt(eps) * b_j |G_j|^2 / s_x, s_x the scale of the
        # primal block: the eliminated term b_j |G_j|^2 / alpha_hat then never exceeds the
        # primal block by more than 1/sqrt(eps), and the perturbation is sqrt(eps) relative
        # to it, so each refinement sweep against the exact operator gains a factor of
        # about sqrt(eps), whatever the scaling of G.
        eps = _eps(alpha.dtype)
        scale_x = jnp.maximum(
            jnp.max(jnp.abs(alpha[:nx]), initial=0.0),
            jnp.max(jnp.abs(beta[:nx, None] * jac.jxx), initial=0.0),
        )
        scale_x = jnp.maximum(scale_x, jnp.finfo(alpha.dtype).tiny)
        row_scale = bl * jnp.sum(jac.g**2, axis=1) / scale_x
        alpha_hat = jnp.maximum(al, eps * row_scale + eps**4)
        weight = bl / alpha_hat
        g_own = jac.g * own
        # Condensed matrix diag(a_x) + diag(b_x) (J_xx + (G*own)^T diag(w) G), player by
        # player: player i's rows only see the rows of G that i owns or shares, so the
        # product costs sum_i n_i m_i n instead of n m n (half, for two players).
        core = jac.jxx + self._eliminated(jac.g, weight[:, None] * jac.g)
        mat = jnp.diag(alpha[:nx]) + beta[:nx, None] * core
        lu = _linalg.lu_factor(mat, self.linalg)
        return _KKTOperator(alpha, beta, jac.jxx, jac.g, g_own, alpha_hat, lu, self.linalg)

    def _eliminated(self, g: Array, wg: Array) -> Array:
        """`(G * own)^T (W G)` computed one player's rows at a time."""
        primal = np.asarray(self.primal_owner)
        dual = np.asarray(self.dual_owner, dtype=int)
        players = list(dict.fromkeys(self.primal_owner))
        order, parts = [], []
        for i in players:
            cols = np.nonzero(primal == i)[0]
            rows = np.nonzero((dual == i) | (dual == -1))[0]
            order.append(cols)
            if rows.size == 0:
                parts.append(jnp.zeros((cols.size, g.shape[1]), g.dtype))
                continue
            parts.append(_take(_take(g, rows, 0), cols, 1).T @ _take(wg, rows, 0))
        out = jnp.concatenate(parts, axis=0)
        order = np.concatenate(order)
        if np.array_equal(order, np.arange(order.size)):
            return out
        return out[np.argsort(order)]

    def newton_direction(self, jac, alpha, beta, phi):
        op = self.operator(jac, alpha, beta)
        grad = op.rmatvec(phi)
        d = op.refined_solve(-phi, steps=1)
        return d, grad


def _take(a: Array, idx: np.ndarray, axis: int) -> Array:
    """`a` indexed by the static `idx` along `axis`; a slice when `idx` is a range."""
    if idx.size and np.array_equal(idx, np.arange(idx[0], idx[0] + idx.size)):
        return jax.lax.slice_in_dim(a, int(idx[0]), int(idx[0]) + idx.size, axis=axis)
    return jnp.take(a, jnp.asarray(idx), axis=axis)
