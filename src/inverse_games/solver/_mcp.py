"""Public entry point: `solve_mcp`, differentiable by the implicit function theorem."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jaxtyping import Array, ArrayLike, Bool, Float, PyTree

from ._fischer_burmeister import natural_residual
from ._implicit import _float_leaves, _solve, _solve_batch, _wrap
from ._newton import SemismoothNewton
from ._shard import batch_mesh, for_mesh, pad_batch, shard_over_batch
from ._solution import MCPSolution
from ._structure import AbstractStructure, DenseStructure


def _is_concrete(tree) -> bool:
    return not any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves(tree))


def _check_eager(theta, lower, upper, z0) -> None:
    """Precise errors for concrete (non-traced) input; traced input gets result codes."""
    lo, hi, z = np.asarray(lower), np.asarray(upper), np.asarray(z0)
    if np.isnan(lo).any() or np.isnan(hi).any():
        raise ValueError("solve_mcp: lower/upper contain NaN")
    bad = np.nonzero(lo > hi)[0]
    if bad.size:
        i = int(bad[0])
        raise ValueError(
            f"solve_mcp: lower > upper at {bad.size} index(es), first at {i}: "
            f"lower[{i}]={lo[i]}, upper[{i}]={hi[i]}"
        )
    if np.isposinf(lo).any() or np.isneginf(hi).any():
        raise ValueError("solve_mcp: a lower bound is +inf or an upper bound is -inf")
    if not np.isfinite(z).all():
        raise ValueError("solve_mcp: the initial guess z0 contains NaN or inf")
    for leaf in _float_leaves(theta):
        if not np.isfinite(np.asarray(leaf)).all():
            raise ValueError("solve_mcp: the parameters theta contain NaN or inf")


def _check_types(solver, structure) -> None:
    if not isinstance(solver, SemismoothNewton):
        raise TypeError(f"solver must be a SemismoothNewton, got {type(solver).__name__}")
    if not isinstance(structure, AbstractStructure):
        raise TypeError(f"structure must be an AbstractStructure, got {type(structure).__name__}")


def solve_mcp(
    F: Callable[[Float[Array, " n"], PyTree], Float[Array, " n"]],
    *,
    lower: Float[ArrayLike, " n"],
    upper: Float[ArrayLike, " n"],
    theta: PyTree = None,
    z0: Float[ArrayLike, " n"],
    solver: SemismoothNewton | None = None,
    structure: AbstractStructure | None = None,
    accept: Callable[[Float[Array, " n"], PyTree], Bool[Array, ""]] | None = None,
) -> MCPSolution:
    """Solve the mixed complementarity problem `MCP(F(., theta), lower, upper)`.

    Finds `z` with, for every `i`: `z_i = lower_i` and `F_i >= 0`, or `z_i = upper_i` and
    `F_i <= 0`, or `lower_i < z_i < upper_i` and `F_i = 0` (the stacked KKT conditions of
    a game, paper eq. (local-equilibrium-conditions), are one such problem).

    Args:
        F: `F(z, theta) -> (n,)`, smooth (at least piecewise C^1 with a Lipschitz Jacobian).
            Compilations are cached per `F` object: pass the same function (not a fresh
            lambda per call) to avoid recompiling.
        lower, upper: `(n,)` bounds, `-inf`/`+inf` allowed.
        theta: parameters (any pytree); derivatives of `solution.z` with respect to it
            (and to arrays `F` closes over) go through the implicit function theorem,
            never through the iterations. Bounds, `z0` and `structure` are treated as
            constants (their gradients are stopped); `residual` has a zero tangent.
        z0: `(n,)` initial guess (a previous solution for warm starts); its dtype sets the
            working precision.
        solver: `SemismoothNewton` configuration.
        structure: `DenseStructure()` (default) or a `KKTStructure` for Nash KKT systems.
        accept: optional selection rule `accept(z, theta) -> bool` for solutions reached
            after a restart (see `SemismoothNewton.max_restarts`): a rejected one sends
            the member to its next restart. Solutions reached from `z0` without a
            restart (continuity with the initial guess) are always accepted.

    Returns:
        `MCPSolution` with `z`, `result`, `converged`, `residual`, `iterations`.

    Works under `jax.jit` and `jax.vmap`. Structural misuse (shapes, dtypes) raises at
    trace time; invalid values (NaN/inf, `lower > upper`) raise `ValueError` when the
    input is concrete and give `RESULTS.invalid_input` when traced.
    """
    solver = SemismoothNewton() if solver is None else solver
    structure = DenseStructure() if structure is None else structure
    _check_types(solver, structure)
    z0 = jnp.asarray(z0)
    if z0.ndim != 1:
        raise ValueError(f"solve_mcp: z0 must be a 1-D array of shape (n,), got shape {z0.shape}")
    if not jnp.issubdtype(z0.dtype, jnp.floating):
        z0 = z0.astype(jnp.result_type(float))
    n = z0.shape[0]
    lower = jnp.asarray(lower, dtype=z0.dtype)
    upper = jnp.asarray(upper, dtype=z0.dtype)
    if lower.shape == upper.shape and lower.ndim == 1 and lower.shape != (n,):
        raise ValueError(
            f"solve_mcp: z0 has shape {z0.shape}, but lower and upper have shape "
            f"{lower.shape}: z0 must match the bounds"
        )
    for name, arr in (("lower", lower), ("upper", upper)):
        if arr.shape != (n,):
            raise ValueError(f"solve_mcp: {name} has shape {arr.shape}, expected ({n},) like z0")
    structure.check(n)
    out = jax.eval_shape(F, z0, theta)
    if not isinstance(out, jax.ShapeDtypeStruct) or out.shape != (n,):
        shape = getattr(out, "shape", type(out).__name__)
        raise ValueError(f"solve_mcp: F(z, theta) must return shape ({n},), got {shape}")
    if _is_concrete((theta, lower, upper, z0)):
        _check_eager(theta, lower, upper, z0)
    lower, upper, z0, structure = _constants(lower, upper, z0, structure)
    return _solve_jit(F, theta, lower, upper, z0, solver, structure, accept)


def _constants(*trees):
    """The solution does not depend on the initial guess (locally), and bounds and the
    structure are not differentiated: stop their gradients so that traced values there
    never reach the custom JVP's non-differentiable arguments."""
    return jax.tree_util.tree_map(
        lambda x: lax.stop_gradient(x) if eqx.is_inexact_array(x) else x, trees
    )


def solve_mcp_batch(
    F: Callable[[Float[Array, " n"], PyTree], Float[Array, " n"]],
    *,
    lower: Float[ArrayLike, " n"],
    upper: Float[ArrayLike, " n"],
    theta: PyTree = None,
    z0: Float[ArrayLike, "B n"],
    slots: int | None = None,
    solver: SemismoothNewton | None = None,
    structure: AbstractStructure | None = None,
    accept: Callable[[Float[Array, " n"], PyTree], Bool[Array, ""]] | None = None,
    devices: Sequence[jax.Device] | None = None,
) -> MCPSolution:
    """Solve `B` instances of one MCP family with a work queue of `slots` solves in flight.

    Same problem as `solve_mcp`, batched over the leading axis of `theta` (every array
    leaf) and `z0` `(B, n)`; the bounds are shared. A plain `jax.vmap(solve_mcp)` runs
    every member until the slowest has converged; here a finished member frees its slot
    for the next problem, so the cost follows the mean iteration count. `slots=None` uses
    `min(B, 32)`: on a 2-core CPU wider batches do not run faster per member and make the
    last, slowest members cost more (measured 95 games/s with 16-32 slots, 29 with 128,
    22 for a plain vmap, intersection game, in one run); on a GPU use many more. The last
    few running members finish in a loop of `slots // 8` slots (see `iterate_queue`).
    Differentiable like `solve_mcp` (per-member implicit tangents).

    `devices` (e.g. `jax.devices()`) splits the batch over several devices, one work queue
    of `slots` per device (`slots=None`: `min(B / devices, 32)`); results equal the
    one-device solve to rounding. On a CPU, `jax.devices()` has one device unless
    `inverse_games.use_all_cores()` (which every command calls) or
    `--xla_force_host_platform_device_count` set more before JAX started.

    Structural misuse and invalid shared bounds raise; bad values in members (NaN/inf)
    give `RESULTS.invalid_input` for those members only, even for concrete input, so one
    bad instance never spoils the batch.
    """
    solver = SemismoothNewton() if solver is None else solver
    structure = DenseStructure() if structure is None else structure
    _check_types(solver, structure)
    z0 = jnp.asarray(z0)
    if z0.ndim != 2:
        raise ValueError(f"solve_mcp_batch: z0 must have shape (B, n), got {z0.shape}")
    if not jnp.issubdtype(z0.dtype, jnp.floating):
        z0 = z0.astype(jnp.result_type(float))
    n_batch, n = z0.shape
    if n_batch == 0:
        raise ValueError("solve_mcp_batch: empty batch")
    lower = jnp.asarray(lower, dtype=z0.dtype)
    upper = jnp.asarray(upper, dtype=z0.dtype)
    if lower.shape == upper.shape and lower.ndim == 1 and lower.shape != (n,):
        raise ValueError(
            f"solve_mcp_batch: z0 has shape {z0.shape}, but lower and upper have shape "
            f"{lower.shape}: z0 must be (B, {lower.shape[0]})"
        )
    for name, arr in (("lower", lower), ("upper", upper)):
        if arr.shape != (n,):
            raise ValueError(f"solve_mcp_batch: {name} has shape {arr.shape}, expected ({n},)")
    for leaf in jax.tree_util.tree_leaves(theta):
        if getattr(leaf, "shape", ())[:1] != (n_batch,):
            raise ValueError(
                f"solve_mcp_batch: every theta leaf needs a leading batch axis of {n_batch}, "
                f"got shape {getattr(leaf, 'shape', ())}"
            )
    structure.check(n)
    theta0 = jax.tree_util.tree_map(lambda a: a[0], theta)
    out = jax.eval_shape(F, z0[0], theta0)
    if not isinstance(out, jax.ShapeDtypeStruct) or out.shape != (n,):
        shape = getattr(out, "shape", type(out).__name__)
        raise ValueError(f"solve_mcp_batch: F(z, theta) must return shape ({n},), got {shape}")
    if _is_concrete((lower, upper)):
        lo, hi = np.asarray(lower), np.asarray(upper)
        if (lo > hi).any() or np.isnan(lo).any() or np.isnan(hi).any():
            raise ValueError("solve_mcp_batch: lower > upper (or NaN bounds) at some index")
        if np.isposinf(lo).any() or np.isneginf(hi).any():
            raise ValueError("solve_mcp_batch: a lower bound is +inf or an upper bound is -inf")
    mesh = batch_mesh(devices)
    per_device = n_batch if mesh is None else -(-n_batch // mesh.size)
    slots = min(per_device, 32) if slots is None else int(slots)
    if slots < 1:
        raise ValueError(f"solve_mcp_batch: slots must be >= 1, got {slots}")
    lower, upper, z0, structure = _constants(lower, upper, z0, structure)
    if mesh is not None:
        return _solve_sharded_jit(
            F, theta, lower, upper, z0, solver, for_mesh(structure, mesh), slots, accept, mesh
        )
    return _solve_batch_jit(F, theta, lower, upper, z0, solver, structure, slots, accept)


@eqx.filter_jit
def _solve_sharded_jit(F, theta, lower, upper, z0, solver, structure, slots, accept, mesh):
    n_batch = z0.shape[0]

    def per_device(rep, bat):
        # F (and accept) are closure-converted per device: arrays they close over enter the
        # shard_map as replicated constants, so their derivatives sum over the devices.
        lower, upper = rep
        theta, z0s = bat
        return _solve_batch_jit(F, theta, lower, upper, z0s, solver, structure,
                                min(slots, z0s.shape[0]), accept, wrap=False)  # fmt: skip

    batched = pad_batch((theta, z0), n_batch, mesh.size)
    out = shard_over_batch(per_device, mesh, (lower, upper), batched)
    return _wrap(jax.tree_util.tree_map(lambda a: a[:n_batch], out))


@eqx.filter_jit
def _solve_batch_jit(F, theta, lower, upper, z0, solver, structure, slots, accept, wrap=True):
    theta0 = jax.tree_util.tree_map(lambda a: a[0], theta)
    fn = eqx.filter_closure_convert(F, z0[0], theta0)
    if accept is not None:
        accept = eqx.filter_closure_convert(accept, z0[0], theta0)
    out = _solve_batch(
        _Cast(fn, z0.dtype),
        theta,
        lower=lower,
        upper=upper,
        z0s=z0,
        solver=solver,
        structure=structure,
        slots=slots,
        accept=accept,
    )
    return _wrap(out) if wrap else out


@eqx.filter_jit
def _solve_jit(F, theta, lower, upper, z0, solver, structure, accept) -> MCPSolution:
    # Compiled once per (F, shapes, options): eager calls are fast after the first, and the
    # call inlines into an enclosing jit. Pass the same F object (not a fresh lambda) to
    # reuse the compilation.
    fn = eqx.filter_closure_convert(F, z0, theta)
    if accept is not None:
        accept = eqx.filter_closure_convert(accept, z0, theta)
    # Cast F's output to the working dtype so float32 solves stay float32.
    out = _solve(
        _Cast(fn, z0.dtype),
        theta,
        lower=lower,
        upper=upper,
        z0=z0,
        solver=solver,
        structure=structure,
        accept=accept,
    )
    return _wrap(out)


class _Cast(eqx.Module):
    fn: Callable
    dtype: np.dtype = eqx.field(static=True)

    def __call__(self, z, theta):
        return jnp.asarray(self.fn(z, theta), dtype=self.dtype)


def residual(F, z, theta, lower, upper) -> Array:
    """Natural residual `|z - clip(z - F(z, theta), lower, upper)|_inf` (for checks)."""
    return natural_residual(z, F(z, theta), lower, upper)
