"""Generalised Nash equilibrium problems and their stacked KKT conditions.

A `GNEP` is the paper's eq. (forward-gnep) in flat form: player `i` controls the block
`x_i` of the stacked decision vector `x`, minimises `J_i(x, args)` subject to its private
constraints `g_i(x, args) >= 0`, the shared constraints, and box bounds on `x_i`. Its
local equilibrium conditions (paper eq. (local-equilibrium-conditions)) form the MCP

    z = (x, lam),  F(z) = ( [grad_{x_i} L_i(x, lam_i)]_i , g(x) ),  lam >= 0,
    L_i = J_i - lam_i^T g_i - lam_s^T g_s,

with box-bounded `x` (box bounds need no multipliers: the MCP bounds carry them). A
trajectory game, a contingency game or any other assembly of players becomes a `GNEP` and
reuses the same solver and implicit differentiation.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, PyTree

from ..solver import (
    AbstractStructure,
    KKTStructure,
    MCPSolution,
    SemismoothNewton,
    solve_mcp,
    solve_mcp_batch,
)
from ..solver._structure import _KKTJac


class GNEPSolution(eqx.Module):
    """Equilibrium of a `GNEP`: decisions `x (n,)`, multipliers `(m,)`, solver report."""

    x: Float[Array, " n"]
    multipliers: Float[Array, " m"]
    mcp: MCPSolution

    @property
    def converged(self):
        return self.mcp.converged

    @property
    def residual(self):
        return self.mcp.residual

    @property
    def iterations(self):
        return self.mcp.iterations


class GNEP(eqx.Module):
    """A generalised Nash equilibrium problem over a stacked decision vector.

    Attributes:
        sizes: number of decision variables of each player; `x` stacks them in order.
        fn: `fn(x, args) -> (costs, g)`: the players' costs `J_i` `(N,)` and all
            inequality rows `g(x) >= 0` `(m,)` (evaluated together so that shared work,
            such as a trajectory rollout, is done once).
        constraint_owner: length-`m` player index of every row; `-1` marks a shared row
            (a single multiplier entering every player's conditions, the variational GNE).
        lower, upper: `(n,)` box bounds on `x` (`+-inf` allowed).
        kkt_structure: optional `KKTStructure` (subclass) with a problem-specific
            linearisation of the KKT function; it must describe the same owners. `None`
            (default) uses the symmetric-Hessian linearisation of `_GNEPStructure`; a plain
            `KKTStructure` would differentiate the stacked KKT map generically (about N
            times the work).
    """

    sizes: tuple[int, ...] = eqx.field(static=True)
    fn: Callable[[Array, PyTree], tuple[Array, Array]]
    constraint_owner: tuple[int, ...] = eqx.field(static=True)
    lower: Float[Array, " n"]
    upper: Float[Array, " n"]
    kkt_structure: KKTStructure | None = None

    def __check_init__(self):
        n_players = len(self.sizes)
        if n_players == 0 or any(s <= 0 for s in self.sizes):
            raise ValueError(f"GNEP: every player needs >= 1 decision variable, got {self.sizes}")
        if self.lower.shape != (self.n,) or self.upper.shape != (self.n,):
            raise ValueError(
                f"GNEP: lower/upper must have shape ({self.n},), got "
                f"{self.lower.shape} and {self.upper.shape}"
            )
        if any(not -1 <= o < n_players for o in self.constraint_owner):
            raise ValueError("GNEP: constraint_owner entries must be -1 or a player index")

    @property
    def n(self) -> int:
        return sum(self.sizes)

    @property
    def n_players(self) -> int:
        return len(self.sizes)

    @property
    def m(self) -> int:
        return len(self.constraint_owner)

    @property
    def player_of_variable(self) -> np.ndarray:
        return np.repeat(np.arange(self.n_players), self.sizes)

    @property
    def structure(self) -> KKTStructure:
        primal_owner = tuple(int(p) for p in self.player_of_variable)
        if self.kkt_structure is not None:
            s = self.kkt_structure
            if s.primal_owner != primal_owner or s.dual_owner != self.constraint_owner:
                raise ValueError("GNEP: kkt_structure describes different owners")
            return s
        return _GNEPStructure(
            primal_owner=primal_owner, dual_owner=self.constraint_owner, problem=self
        )

    def lagrangian(self, i, x, lam, args):
        """Player `i`'s Lagrangian `J_i - lam . (own_i * g)` and the constraints `g`
        (`i` may be traced)."""
        owner = jnp.asarray(np.asarray(self.constraint_owner, dtype=int))
        own = ((owner == i) | (owner == -1)).astype(x.dtype)
        costs, g = self.fn(x, args)
        return costs[i] - jnp.dot(own * lam, g), g

    def kkt(self, z: Float[Array, " n_plus_m"], args: PyTree) -> Float[Array, " n_plus_m"]:
        """The MCP function `F(z, args)` of the stacked KKT conditions."""
        n = self.n
        x, lam = z[:n], z[n:]
        owner = np.asarray(self.constraint_owner, dtype=int)
        # mask[i, j]: does multiplier j enter player i's Lagrangian?
        mask = (owner[None, :] == np.arange(self.n_players)[:, None]) | (owner[None, :] == -1)

        def lagrangians(x_):
            costs, g = self.fn(x_, args)
            return costs - mask.astype(x_.dtype) @ (lam * g), g

        jac, g = jax.jacrev(lagrangians, has_aux=True)(x)
        stationarity = jac[self.player_of_variable, np.arange(n)]
        return jnp.concatenate([stationarity, g])

    def mcp_bounds(self) -> tuple[Array, Array]:
        inf = jnp.full((self.m,), jnp.inf, dtype=self.lower.dtype)
        return (
            jnp.concatenate([self.lower, jnp.zeros_like(inf)]),
            jnp.concatenate([self.upper, inf]),
        )

    def check_args(self, args: PyTree) -> None:
        """Trace-time check that costs and constraints have the documented shapes."""
        x = jax.ShapeDtypeStruct((self.n,), self.lower.dtype)
        out = jax.eval_shape(self.fn, x, args)
        if not (isinstance(out, tuple) and len(out) == 2):
            raise ValueError("GNEP: fn(x, args) must return a pair (costs, constraints)")
        c, g = out
        if getattr(c, "shape", None) != (self.n_players,):
            raise ValueError(
                f"GNEP: fn(x, args) must return costs of shape ({self.n_players},), got "
                f"{getattr(c, 'shape', c)}"
            )
        if getattr(g, "shape", None) != (self.m,):
            raise ValueError(
                f"GNEP: fn(x, args) must return constraints of shape ({self.m},) to match "
                f"constraint_owner, got {getattr(g, 'shape', g)}"
            )


def solve_gnep(
    problem: GNEP,
    args: PyTree,
    *,
    x0: Float[Array, " n"] | None = None,
    multipliers0: Float[Array, " m"] | None = None,
    solver: SemismoothNewton | None = None,
    structure: AbstractStructure | None = None,
    accept: Callable | None = None,
) -> GNEPSolution:
    """Solve a `GNEP` for the parameters `args` (differentiable, via the IFT).

    `x0`/`multipliers0` warm-start the solve (zeros by default). `structure` overrides
    the linear algebra (default `problem.structure`; `DenseStructure()` gives the slower,
    more robust Levenberg-Marquardt steps). `accept(z, args) -> bool` is the selection
    rule for solutions found after a restart (see `solve_mcp`). Acts on one problem;
    `jax.vmap` it over `args` and the warm starts for batches.
    """
    problem.check_args(args)
    dtype = problem.lower.dtype
    x0 = jnp.zeros((problem.n,), dtype) if x0 is None else jnp.asarray(x0, dtype)
    lam0 = (
        jnp.zeros((problem.m,), dtype) if multipliers0 is None else jnp.asarray(multipliers0, dtype)
    )
    if x0.shape != (problem.n,):
        raise ValueError(f"solve_gnep: x0 has shape {x0.shape}, expected ({problem.n},)")
    if lam0.shape != (problem.m,):
        raise ValueError(
            f"solve_gnep: multipliers0 has shape {lam0.shape}, expected ({problem.m},)"
        )
    lower, upper = problem.mcp_bounds()
    # Multipliers must start feasible (>= 0) for the warm start to mean anything.
    z0 = jnp.concatenate([x0, jnp.maximum(lam0, 0.0)])
    sol = solve_mcp(
        problem.kkt,
        lower=lower,
        upper=upper,
        theta=args,
        z0=z0,
        solver=solver,
        structure=problem.structure if structure is None else structure,
        accept=accept,
    )
    return GNEPSolution(x=sol.z[: problem.n], multipliers=sol.z[problem.n :], mcp=sol)


def solve_gnep_batch(
    problem: GNEP,
    args: PyTree,
    *,
    x0: Float[Array, "B n"] | None = None,
    multipliers0: Float[Array, "B m"] | None = None,
    slots: int | None = None,
    solver: SemismoothNewton | None = None,
    structure: AbstractStructure | None = None,
    accept: Callable | None = None,
    devices: Sequence[jax.Device] | None = None,
) -> GNEPSolution:
    """`solve_gnep` for a batch (leading axis of every leaf of `args`), with the work
    queue of `solve_mcp_batch`: cost follows the mean, not the maximum, iteration count.
    `devices` splits the batch over devices as in `solve_mcp_batch`."""
    leaves = jax.tree_util.tree_leaves(args)
    if not leaves:
        raise ValueError("solve_gnep_batch: args must contain batched arrays")
    n_batch = leaves[0].shape[0]
    dtype = problem.lower.dtype
    one = jax.tree_util.tree_map(lambda a: a[0], args)
    problem.check_args(one)
    x0 = jnp.zeros((n_batch, problem.n), dtype) if x0 is None else jnp.asarray(x0, dtype)
    lam0 = (
        jnp.zeros((n_batch, problem.m), dtype)
        if multipliers0 is None
        else jnp.asarray(multipliers0, dtype)
    )
    if x0.shape != (n_batch, problem.n) or lam0.shape != (n_batch, problem.m):
        raise ValueError(
            f"solve_gnep_batch: warm starts must have shapes ({n_batch}, {problem.n}) and "
            f"({n_batch}, {problem.m}), got {x0.shape} and {lam0.shape}"
        )
    lower, upper = problem.mcp_bounds()
    z0 = jnp.concatenate([x0, jnp.maximum(lam0, 0.0)], axis=1)
    sol = solve_mcp_batch(
        problem.kkt,
        lower=lower,
        upper=upper,
        theta=args,
        z0=z0,
        slots=slots,
        solver=solver,
        structure=problem.structure if structure is None else structure,
        accept=accept,
        devices=devices,
    )
    return GNEPSolution(x=sol.z[:, : problem.n], multipliers=sol.z[:, problem.n :], mcp=sol)


class _GNEPStructure(KKTStructure):
    """`KKTStructure` whose linearisation uses the symmetry of each player's Hessian.

    Player `i`'s stationarity rows are `grad_{x_i} L_i`, so their Jacobian rows are
    `hess(L_i)[x_i, :] = hess(L_i)[:, x_i]^T`: Hessian-vector products along player `i`'s
    own directions only. Over all players that is `n` tangents in total instead of `N n`
    for differentiating the stacked stationarity function, and the constraint Jacobian
    comes out of the same forward passes.
    """

    problem: GNEP

    def linearise(self, fn, z, theta):
        del fn  # the problem's own functions give the same numbers, cheaper
        prob = self.problem
        n = prob.n
        x, lam = z[:n], z[n:]
        owner = jnp.asarray(prob.player_of_variable)

        def grad_and_g(x_, i):
            return jax.grad(prob.lagrangian, argnums=1, has_aux=True)(i, x_, lam, theta)

        def column(v, i):
            # hess(L_i) e_k with i the owner of x_k: row k of d(stationarity)/dx.
            return jax.jvp(lambda x_: grad_and_g(x_, i), (x,), (v,))[1]

        jxx, g_dir = jax.vmap(column)(jnp.eye(n, dtype=z.dtype), owner)
        return _KKTJac(jxx=jxx, g=g_dir.T)
