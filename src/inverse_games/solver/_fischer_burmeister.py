"""The Fischer-Burmeister reformulation of a box-constrained MCP.

An MCP with bounds `l <= z <= u` asks, for every component `i`, for one of
    z_i = l_i and F_i >= 0,   z_i = u_i and F_i <= 0,   l_i < z_i < u_i and F_i = 0.
With the Fischer-Burmeister function `phi(a, b) = a + b - sqrt(a^2 + b^2)`, which is zero
exactly when `a >= 0, b >= 0, ab = 0`, the conditions become the square nonsmooth system
`Phi(z) = 0` with (Billups, 1995)

    both bounds finite:  Phi_i = phi(z_i - l_i, -phi(u_i - z_i, -F_i))
    only lower finite:   Phi_i = phi(z_i - l_i, F_i)
    only upper finite:   Phi_i = -phi(u_i - z_i, -F_i)
    free:                Phi_i = F_i

Every component depends on `(z_i, F_i)` only, so an element of the generalised (B-)Jacobian
is `diag(alpha) + diag(beta) dF/dz`; `alpha` and `beta` are returned alongside `Phi`.
"""

from __future__ import annotations

import math

import jax.numpy as jnp
from jaxtyping import Array, Float

_DEGENERATE = 1.0 - 1.0 / math.sqrt(2.0)


def _phi(a: Array, b: Array, mu=0.0) -> tuple[Array, Array, Array]:
    """(Smoothed) Fischer-Burmeister function and its partial derivatives (elementwise).

    `phi_mu(a, b) = a + b - sqrt(a^2 + b^2 + 2 mu^2)` is zero exactly when `a, b > 0` and
    `ab = mu^2` (the central path of interior-point methods); `mu = 0` is the plain one.
    """
    r = jnp.sqrt(a * a + b * b + 2.0 * mu * mu)
    s = a + b
    # (2ab - 2mu^2) / (a + b + r) equals a + b - r but avoids cancellation when a, b > 0.
    safe_den = jnp.where(s > 0, s + r, 1.0)
    value = jnp.where(s > 0, 2.0 * (a * b - mu * mu) / safe_den, s - r)
    safe_r = jnp.where(r > 0, r, 1.0)
    # At a = b = 0 the function is not differentiable; (1 - 1/sqrt2, 1 - 1/sqrt2) is an
    # element of its generalised gradient (the direction (1, 1) on the unit circle).
    da = jnp.where(r > 0, 1.0 - a / safe_r, _DEGENERATE)
    db = jnp.where(r > 0, 1.0 - b / safe_r, _DEGENERATE)
    return value, da, db


def fischer_burmeister(
    z: Float[Array, " n"],
    f: Float[Array, " n"],
    lower: Float[Array, " n"],
    upper: Float[Array, " n"],
    mu: float | Float[Array, ""] = 0.0,
) -> tuple[Float[Array, " n"], Float[Array, " n"], Float[Array, " n"]]:
    """Return `(Phi, alpha, beta)` with `dPhi = alpha * dz + beta * dF` componentwise;
    `mu > 0` smooths every Fischer-Burmeister function (see `_phi`)."""
    has_l = jnp.isfinite(lower)
    has_u = jnp.isfinite(upper)
    lo = jnp.where(has_l, lower, 0.0)
    hi = jnp.where(has_u, upper, 0.0)

    # Inner term: w = -phi(u - z, -F) when the upper bound is finite, else F.
    pu, pua, pub = _phi(jnp.where(has_u, hi - z, 1.0), -f, mu)
    w = jnp.where(has_u, -pu, f)
    dw_dz = jnp.where(has_u, pua, 0.0)  # d(-phi(u - z, -F))/dz = phi_a
    dw_df = jnp.where(has_u, pub, 1.0)  # d(-phi(u - z, -F))/dF = phi_b

    # Outer term: phi(z - l, w) when the lower bound is finite, else w.
    pl, pla, plb = _phi(jnp.where(has_l, z - lo, 1.0), w, mu)
    value = jnp.where(has_l, pl, w)
    alpha = jnp.where(has_l, pla + plb * dw_dz, dw_dz)
    beta = jnp.where(has_l, plb * dw_df, dw_df)
    return value, alpha, beta


def natural_residual(
    z: Float[Array, " n"],
    f: Float[Array, " n"],
    lower: Float[Array, " n"],
    upper: Float[Array, " n"],
) -> Float[Array, ""]:
    """Infinity norm of `z - clip(z - F, lower, upper)`; zero exactly at solutions."""
    return jnp.max(jnp.abs(z - jnp.clip(z - f, lower, upper)), initial=0.0)
