"""Solving trajectory games: `solve_game` (one), `solve_games` (a batch on a work queue),
their `GameSolution`, and the receding-horizon warm start `shift_warm_start`.

The game's KKT conditions come from `TrajectoryGame.gnep` (controls as the only primal
unknowns); the solves are one compilation per game, shapes and solver options.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, PyTree

from ..solver import AbstractStructure, MCPSolution, SemismoothNewton
from ._gnep import solve_gnep, solve_gnep_batch
from ._params import as_param_arrays
from ._trajectory_game import Trajectory, TrajectoryGame


class _AcceptTrajectory(eqx.Module):
    """A trajectory-level selection rule `accept(trajectory, params)` as the solver's
    `accept(z, (initial_state, params))`."""

    game: TrajectoryGame
    rule: Callable

    def __call__(self, z, args):
        x0, params = args
        return self.rule(self.game.rollout(x0, z[: self.game.n_controls]), params)


def shift_warm_start(
    z: Float[Array, " n_z"],
    horizon: int,
    control_dims: tuple[int, ...],
    layout: tuple[tuple[int, int], ...],
) -> Float[Array, " n_z"]:
    """Advance a flat MCP vector (controls, then multiplier groups) by one step, the last
    step repeated: the receding-horizon warm start. `layout` is `GameSolution.layout`."""
    parts, start = [], 0
    for d in control_dims:
        u = z[start : start + horizon * d].reshape(horizon, d)
        parts.append(jnp.concatenate([u[1:], u[-1:]], axis=0).reshape(-1))
        start += horizon * d
    for _, width in layout:
        mu = z[start : start + horizon * width].reshape(horizon, width)
        parts.append(jnp.concatenate([mu[1:], mu[-1:]], axis=0).reshape(-1))
        start += horizon * width
    if start != z.shape[0]:
        raise ValueError(f"shift_warm_start: layout covers {start} entries, z has {z.shape[0]}")
    return jnp.concatenate(parts)


class GameSolution(eqx.Module):
    """Equilibrium of a trajectory game.

    Attributes:
        trajectory: the players' states `(T + 1, nx_i)` and controls `(T, nu_i)`.
        multipliers: `(m,)` constraint multipliers, group by group (`constraint_layout`).
        mcp: the solver report (`z`, `result`, `residual`, `iterations`).
    """

    trajectory: Trajectory
    multipliers: Float[Array, " m"]
    mcp: MCPSolution
    layout: tuple[tuple[int, int], ...] = eqx.field(static=True)

    def shifted(self) -> Float[Array, " n_z"]:
        """Warm start for the next receding-horizon step: controls and multipliers
        advanced by one step, the last step repeated. Acts on one solution; for a batch
        use `jax.vmap(lambda s: s.shifted())(solutions)`."""
        if self.multipliers.ndim != 1:
            raise ValueError(
                "GameSolution.shifted acts on one solution; for a batch use "
                "jax.vmap(lambda s: s.shifted())(solutions)"
            )
        horizon = self.controls[0].shape[0]
        dims = tuple(u.shape[1] for u in self.controls)
        return shift_warm_start(self.mcp.z, horizon, dims, self.layout)

    @property
    def converged(self):
        return self.mcp.converged

    @property
    def residual(self):
        return self.mcp.residual

    @property
    def iterations(self):
        return self.mcp.iterations

    @property
    def states(self):
        return self.trajectory.states

    @property
    def controls(self):
        return self.trajectory.controls


def solve_game(
    game: TrajectoryGame,
    initial_state: Float[Array, " nx"],
    params: PyTree,
    *,
    warm_start: GameSolution | Array | None = None,
    solver: SemismoothNewton | None = None,
    accept: Callable[[Trajectory, PyTree], Array] | None = None,
) -> GameSolution:
    """Solve a trajectory game for an open-loop generalised Nash equilibrium.

    Args:
        game: the `TrajectoryGame`.
        initial_state: joint initial state `(sum nx_i,)`; differentiable.
        params: game parameters (any pytree, e.g. goals); differentiable.
        warm_start: a previous `GameSolution` (used as is; for the next receding-horizon
            step pass `sol.shifted()`) or a raw
            `(n_controls + m,)` vector.
        solver: `SemismoothNewton` options.
        accept: equilibrium selection rule `accept(trajectory, params) -> bool` for
            solutions found after a restart (the solver restarts a stalled solve, see
            `SemismoothNewton.max_restarts`): a restart can land on another equilibrium
            than the one the warm start tracks, and a rejected one (say, a predicted
            collision) sends the solve to its next restart. Solutions reached from the
            warm start itself are always kept (continuity with the previous plan).

    Returns:
        `GameSolution`. Acts on one game; `jax.vmap` over initial states, parameters and
        warm starts for batches.

    Array-like leaves of `params` (lists or tuples of numbers, numpy arrays, floats) are
    converted to JAX arrays first; a cost or constraint that fails on the given params
    (e.g. a goal of the wrong shape) raises a ValueError naming it and the shapes.
    Shapes are checked at trace time (so also under `jax.jit` / `jax.vmap`): params
    against the game's `param_spec` where it declares one, the initial state and the warm
    start against the game's dimensions; a mismatch raises a ValueError naming the
    argument, the expected and the given shape, before anything is solved. Values a spec
    constrains (contingency weights, risk) raise when concrete and give
    `RESULTS.invalid_input` when traced.
    """
    params = as_param_arrays(params, "solve_game")
    if game.param_spec is not None:
        params = game.param_spec.check(params, "solve_game")
    x0 = jnp.asarray(initial_state)
    if not jnp.issubdtype(x0.dtype, jnp.floating):
        x0 = x0.astype(jnp.result_type(float))
    if x0.shape != (game.state_dim,):
        raise ValueError(
            f"solve_game: initial_state has shape {x0.shape}, expected ({game.state_dim},) "
            f"(players' state dims {game.state_dims})"
        )
    z = None
    if warm_start is not None:
        z = warm_start.mcp.z if isinstance(warm_start, GameSolution) else jnp.asarray(warm_start)
    _check_finite("initial_state", x0)
    _check_finite("params", params)
    _check_finite("warm_start", z)
    return _solve_game(game, x0, params, z, solver, accept)


def _check_finite(name: str, tree) -> None:
    """Eager NaN/inf check with a clear message (skipped for traced values, which get
    `RESULTS.invalid_input` from the solver instead)."""
    for leaf in jax.tree_util.tree_leaves(tree):
        if isinstance(leaf, jax.core.Tracer) or not hasattr(leaf, "dtype"):
            continue
        if jnp.issubdtype(leaf.dtype, jnp.inexact) and not np.isfinite(np.asarray(leaf)).all():
            raise ValueError(f"solve_game: {name} contains NaN or inf")


@eqx.filter_jit
def _solve_game(game, x0, params, z, solver, accept) -> GameSolution:
    # One compilation per (game, shapes, solver); eager calls reuse it.
    problem = game.gnep(params, x0.dtype)
    n = problem.n
    # Checked here, at trace time, where the layout is known anyway: computing it eagerly
    # re-traces every stage function on every call (milliseconds per call).
    if z is not None and z.shape != (n + problem.m,):
        raise ValueError(
            f"solve_game: warm_start has shape {z.shape}, expected ({n + problem.m},) "
            f"({n} controls + {problem.m} multipliers)"
        )
    u0, lam0 = (None, None) if z is None else (z[:n], z[n:])
    sol = solve_gnep(
        problem,
        (x0, params),
        x0=u0,
        multipliers0=lam0,
        solver=solver,
        accept=None if accept is None else _AcceptTrajectory(game, accept),
    )
    traj = game.rollout(x0, sol.x)
    layout = tuple((b.owner, b.width) for b in game.constraint_layout(x0.dtype, params))
    return GameSolution(trajectory=traj, multipliers=sol.multipliers, mcp=sol.mcp, layout=layout)


def solve_games(
    game: TrajectoryGame,
    initial_states: Float[Array, "B nx"],
    params: PyTree,
    *,
    warm_starts: Array | None = None,
    slots: int | None = None,
    solver: SemismoothNewton | None = None,
    structure: AbstractStructure | None = None,
    accept: Callable[[Trajectory, PyTree], Array] | None = None,
    devices: Sequence[jax.Device] | None = None,
) -> GameSolution:
    """Solve `B` instances of one game (batched initial states and parameters).

    Like `jax.vmap(solve_game)` but with a work queue of `slots` solves in flight (default
    `min(B, 32)`): a converged instance frees its slot for the next, so a few hard
    instances do not make every instance iterate as long as they do. `warm_starts` is
    `(B, n_controls + m)` (e.g. `jax.vmap(GameSolution.shifted)(previous)`). Returns a
    batched `GameSolution`; members with bad values are flagged `invalid_input`.
    `accept` is the selection rule of `solve_game`. `devices` (e.g. `jax.devices()`)
    splits the batch over devices, one work queue per device (`solve_mcp_batch`).
    `structure=DenseStructure()` trades speed for robustness (Levenberg-Marquardt steps
    on the full KKT system; used to rescue failed solves). Array-like leaves of `params`
    are converted to JAX arrays first, and shapes are checked as in `solve_game`: every
    argument's members (after the leading batch axis) and the batch sizes, which must
    agree. Invalid values a spec constrains flag their members `invalid_input` (concrete
    or not, like NaN).
    """
    params = as_param_arrays(params, "solve_games")
    x0 = jnp.asarray(initial_states)
    if not jnp.issubdtype(x0.dtype, jnp.floating):
        x0 = x0.astype(jnp.result_type(float))
    if x0.ndim != 2 or x0.shape[1] != game.state_dim:
        raise ValueError(
            f"solve_games: initial_states has shape {x0.shape}, expected (B, {game.state_dim})"
        )
    n_batch = x0.shape[0]
    for leaf in jax.tree_util.tree_leaves(params):
        if getattr(leaf, "shape", ())[:1] != (n_batch,):
            raise ValueError(
                f"solve_games: every params leaf needs a leading batch axis of {n_batch}, "
                f"got shape {getattr(leaf, 'shape', ())} (initial_states has shape {x0.shape})"
            )
    if game.param_spec is not None:
        params = game.param_spec.check(params, "solve_games", batch=n_batch)
    if warm_starts is not None:
        warm_starts = jnp.asarray(warm_starts)
        if warm_starts.ndim != 2 or warm_starts.shape[0] != n_batch:
            raise ValueError(
                f"solve_games: warm_starts has shape {warm_starts.shape}, expected "
                f"({n_batch}, n_z) (initial_states has shape {x0.shape})"
            )
    devices = None if devices is None else tuple(devices)
    return _solve_games(game, x0, params, warm_starts, slots, solver, structure, accept, devices)


@eqx.filter_jit
def _solve_games(game, x0, params, z, slots, solver, structure, accept, devices) -> GameSolution:
    one = jax.tree_util.tree_map(lambda a: a[0], params)
    problem = game.gnep(one, x0.dtype)
    n = problem.n
    if z is not None and z.shape != (x0.shape[0], n + problem.m):
        raise ValueError(
            f"solve_games: warm_starts has shape {z.shape}, expected "
            f"({x0.shape[0]}, {n + problem.m})"
        )
    u0, lam0 = (None, None) if z is None else (z[:, :n], z[:, n:])
    sol = solve_gnep_batch(
        problem,
        (x0, params),
        x0=u0,
        multipliers0=lam0,
        slots=slots,
        solver=solver,
        structure=structure,
        accept=None if accept is None else _AcceptTrajectory(game, accept),
        devices=devices,
    )
    traj = jax.vmap(game.rollout)(x0, sol.x)
    layout = tuple((b.owner, b.width) for b in game.constraint_layout(x0.dtype, one))
    return GameSolution(trajectory=traj, multipliers=sol.multipliers, mcp=sol.mcp, layout=layout)
