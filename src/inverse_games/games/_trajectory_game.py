"""Open-loop N-player trajectory games (in the spirit of TrajectoryGamesBase.jl).

Each player has dynamics, a stage cost summed over the horizon, stage-wise private
inequality constraints, and box bounds on its states and controls. Stage functions see
the joint state after the step and the joint controls of the step,
`(states_{t+1}, controls_t)`, for `t = 0..T-1`. The decision variables
are the controls only: states are eliminated by rolling the dynamics out from the
initial state. Why: for the intersection game this gives 60 primal unknowns instead of
180 (plus 120 dynamics multipliers), and after the KKT elimination the Newton system is a
dense 60 x 60 one; keeping states with dynamics as equality constraints would make the
system larger and only banded, which does not pay at horizon 15 on a CPU. State bounds
become inequality rows on the rolled-out states; control bounds are MCP box bounds and need
no multipliers.
"""

from __future__ import annotations

from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, PyTree

from ..solver import AbstractStructure, MCPSolution, SemismoothNewton
from ._dynamics import AbstractDynamics
from ._gnep import GNEP, solve_gnep, solve_gnep_batch
from ._stagewise import StagewiseStructure


class Trajectory(eqx.Module):
    """Joint trajectory: `states[i]` is `(T + 1, nx_i)` (row 0 the initial state),
    `controls[i]` is `(T, nu_i)`; `controls[i][t]` moves `states[i][t]` to `states[i][t+1]`."""

    states: tuple[Float[Array, "T1 nx"], ...]
    controls: tuple[Float[Array, "T nu"], ...]


def _bounds(bounds, dim, name) -> tuple[np.ndarray, np.ndarray]:
    if bounds is None:
        return np.full(dim, -np.inf), np.full(dim, np.inf)
    lo, hi = (np.broadcast_to(np.asarray(b, dtype=float), (dim,)).copy() for b in bounds)
    if np.isnan(lo).any() or np.isnan(hi).any():
        raise ValueError(f"{name} contain NaN")
    if (lo > hi).any():
        i = int(np.nonzero(lo > hi)[0][0])
        raise ValueError(f"{name}: lower > upper at index {i} ({lo[i]} > {hi[i]})")
    return lo, hi


def _is_number_list(x) -> bool:
    """A (nested) plain list or tuple of numbers, such as `[[0.15, 0.5], [0.1, -0.2]]`
    (named tuples and other containers are pytree structure, not arrays)."""
    if type(x) not in (list, tuple) or len(x) == 0:
        return False
    return all(
        _is_number_list(v)
        or (isinstance(v, int | float | np.number) and not isinstance(v, bool | np.bool_))
        for v in x
    )


def as_param_arrays(params: PyTree, where: str = "solve_game") -> PyTree:
    """`params` with its array-like leaves as JAX arrays: plain lists and tuples of numbers
    (floating point), numpy arrays and Python floats. Without this a list's numbers would
    be separate static leaves and a user's cost would meet a Python list inside a trace."""

    def convert(x):
        if _is_number_list(x):
            try:
                array = np.asarray(x, dtype=float)
            except ValueError:
                raise ValueError(
                    f"{where}: params entry {x!r} is a ragged list, not an array"
                ) from None
            return jnp.asarray(array, dtype=jnp.result_type(float))
        if isinstance(x, np.ndarray | np.generic) and not isinstance(x, np.bool_):
            return jnp.asarray(x)
        if isinstance(x, float):
            return jnp.asarray(x, dtype=jnp.result_type(float))
        return x

    return jax.tree_util.tree_map(convert, params, is_leaf=_is_number_list)


def _shapes(tree) -> str:
    """Shapes of a pytree's leaves, for messages: `(2, 2)` or `{'goal': (3,)}`."""
    shapes = jax.tree_util.tree_map(lambda a: tuple(np.shape(a)), tree)
    return str(shapes)


def _eval_stage_fn(fn, what: str, x_t, u_t, params):
    """`jax.eval_shape` of a user's stage function; a failure (typically params of the
    wrong shape) becomes a ValueError naming the function and the shapes it was given."""
    try:
        return jax.eval_shape(fn, x_t, u_t, params)
    except (TypeError, ValueError, IndexError) as err:
        first = str(err).strip().splitlines()[0] if str(err).strip() else ""
        raise ValueError(
            f"TrajectoryGame: {what} failed on players' states {_shapes(x_t)}, controls "
            f"{_shapes(u_t)} and params of shape {_shapes(params)} (wrong params shape?): "
            f"{type(err).__name__}: {first}"
        ) from err


class Player(eqx.Module):
    """One player of a trajectory game.

    Attributes:
        dynamics: the player's `AbstractDynamics`.
        cost: stage cost `cost(states_t, controls_t, params) -> scalar`; the player
            minimises its sum over `t = 0..T-1`. `states_t` is the tuple of all players'
            states at `t + 1`, `controls_t` the tuple of their controls at `t`.
        constraints: optional stage constraint
            `constraints(states_t, controls_t, params) -> (k,)`, required `>= 0` at every
            step (lane keeping, obstacles, ...).
        state_bounds, control_bounds: `(lower, upper)` per component (scalars broadcast,
            `+-inf` for none); state bounds apply at `t = 1..T`.
    """

    dynamics: AbstractDynamics
    cost: Callable
    constraints: Callable | None
    state_bounds: tuple[tuple[float, ...], tuple[float, ...]] = eqx.field(static=True)
    control_bounds: tuple[tuple[float, ...], tuple[float, ...]] = eqx.field(static=True)

    def __init__(
        self,
        dynamics: AbstractDynamics,
        cost: Callable,
        constraints: Callable | None = None,
        state_bounds=None,
        control_bounds=None,
    ):
        if not isinstance(dynamics, AbstractDynamics):
            raise TypeError(f"Player: dynamics must be an AbstractDynamics, got {dynamics!r}")
        if not callable(cost):
            raise TypeError(
                "Player: cost must be callable: cost(states_t, controls_t, params) -> scalar"
            )
        self.dynamics = dynamics
        self.cost = cost
        self.constraints = constraints
        # Stored as tuples of floats: static, hashable, and safe to close over.
        lo, hi = _bounds(state_bounds, dynamics.state_dim, "state_bounds")
        self.state_bounds = (tuple(lo.tolist()), tuple(hi.tolist()))
        lo, hi = _bounds(control_bounds, dynamics.control_dim, "control_bounds")
        self.control_bounds = (tuple(lo.tolist()), tuple(hi.tolist()))


class _StateBoundRows(eqx.Module):
    """Rows `x_i[k] - lo_k >= 0` and `hi_k - x_i[k] >= 0` for the finite state bounds.

    A module (compared by value), not a closure, so that equal games hash equally and
    compiled solves are reused.
    """

    player: int = eqx.field(static=True)
    lower: tuple[tuple[int, float], ...] = eqx.field(static=True)
    upper: tuple[tuple[int, float], ...] = eqx.field(static=True)

    @staticmethod
    def of(player: int, bounds) -> _StateBoundRows | None:
        lo, hi = bounds
        lower = tuple((k, v) for k, v in enumerate(lo) if np.isfinite(v))
        upper = tuple((k, v) for k, v in enumerate(hi) if np.isfinite(v))
        return _StateBoundRows(player, lower, upper) if lower or upper else None

    def __call__(self, states, controls, params):
        x = states[self.player]
        rows = [x[k] - v for k, v in self.lower] + [v - x[k] for k, v in self.upper]
        return jnp.stack(rows)


class _Block(eqx.Module):
    """A group of constraint rows `(T, k)` owned by one player (-1: shared)."""

    owner: int
    width: int


class TrajectoryGame(eqx.Module):
    """An open-loop trajectory game with `players`, horizon `T` and optional shared
    stage constraints `shared_constraints(states_t, controls_t, params) -> (k,)`."""

    players: tuple[Player, ...]
    horizon: int = eqx.field(static=True)
    shared_constraints: Callable | None = None

    def __check_init__(self):
        if len(self.players) == 0:
            raise ValueError("TrajectoryGame needs at least one player")
        if self.horizon < 1:
            raise ValueError(f"TrajectoryGame: horizon must be >= 1, got {self.horizon}")
        for i, p in enumerate(self.players):
            nx, nu = p.dynamics.state_dim, p.dynamics.control_dim
            x = jax.ShapeDtypeStruct((nx,), jnp.result_type(float))
            u = jax.ShapeDtypeStruct((nu,), jnp.result_type(float))
            out = jax.eval_shape(p.dynamics, x, u)
            if getattr(out, "shape", None) != (nx,):
                raise ValueError(
                    f"TrajectoryGame: player {i}'s dynamics map a state ({nx},) and control "
                    f"({nu},) to shape {getattr(out, 'shape', out)}, expected ({nx},)"
                )

    # ---- dimensions ---------------------------------------------------------------------
    @property
    def n_players(self) -> int:
        return len(self.players)

    @property
    def state_dims(self) -> tuple[int, ...]:
        return tuple(p.dynamics.state_dim for p in self.players)

    @property
    def control_dims(self) -> tuple[int, ...]:
        return tuple(p.dynamics.control_dim for p in self.players)

    @property
    def state_dim(self) -> int:
        return sum(self.state_dims)

    @property
    def n_controls(self) -> int:
        return self.horizon * sum(self.control_dims)

    def split_state(self, x: Float[Array, " nx"]) -> tuple[Array, ...]:
        """Split a joint state `(sum nx_i,)` into the players' states."""
        return tuple(jnp.split(x, np.cumsum(self.state_dims)[:-1]))

    def split_controls(self, u_flat: Float[Array, " n"]) -> tuple[Array, ...]:
        """Flat decision vector (player-major, then time) -> per-player `(T, nu_i)`."""
        sizes = [self.horizon * d for d in self.control_dims]
        parts = jnp.split(u_flat, np.cumsum(sizes)[:-1])
        return tuple(
            p.reshape(self.horizon, d) for p, d in zip(parts, self.control_dims, strict=True)
        )

    def step(self, x: Float[Array, " nx"], u: Float[Array, " nu"]) -> Float[Array, " nx"]:
        """Advance the joint state by one step with the joint controls `(sum nu_i,)`."""
        us = jnp.split(u, np.cumsum(self.control_dims)[:-1])
        return jnp.concatenate(
            [
                p.dynamics(x_i, u_i)
                for p, x_i, u_i in zip(self.players, self.split_state(x), us, strict=True)
            ]
        )

    def rollout(self, x0: Float[Array, " nx"], u_flat: Float[Array, " n"]) -> Trajectory:
        """Roll all players' dynamics out from the joint initial state."""
        controls = self.split_controls(u_flat)
        states = []
        for player, x0_i, u_i in zip(self.players, self.split_state(x0), controls, strict=True):

            def step(x, u, dyn=player.dynamics):
                x_next = dyn(x, u)
                return x_next, x_next

            _, xs = jax.lax.scan(step, x0_i, u_i)
            states.append(jnp.concatenate([x0_i[None], xs], axis=0))
        return Trajectory(states=tuple(states), controls=controls)

    # ---- constraints --------------------------------------------------------------------
    def _stage_blocks(self, dtype, params) -> list[tuple[_Block, Callable]]:
        """Constraint groups, each a function `(states_t, controls_t) -> (k,)`."""
        blocks = []
        x_t = tuple(jax.ShapeDtypeStruct((d,), dtype) for d in self.state_dims)
        u_t = tuple(jax.ShapeDtypeStruct((d,), dtype) for d in self.control_dims)

        def width(fn, what):
            out = _eval_stage_fn(fn, what, x_t, u_t, params)
            if len(getattr(out, "shape", (None, None))) != 1:
                raise ValueError(
                    "stage constraints must return a 1-D array (k,), got shape "
                    f"{getattr(out, 'shape', out)}"
                )
            return out.shape[0]

        for i, player in enumerate(self.players):
            if player.constraints is not None:
                k = width(player.constraints, f"player {i}'s stage constraints")
                if k:
                    blocks.append((_Block(i, k), player.constraints))
            rows = _StateBoundRows.of(i, player.state_bounds)
            if rows is not None:
                blocks.append((_Block(i, len(rows.lower) + len(rows.upper)), rows))
        if self.shared_constraints is not None:
            k = width(self.shared_constraints, "the shared constraints")
            if k:
                blocks.append((_Block(-1, k), self.shared_constraints))
        return blocks

    def mcp_size(self, dtype=None, params=None) -> int:
        """Length of the flat MCP vector (controls, then multipliers): the size of a
        warm start."""
        layout = self.constraint_layout(dtype, params)
        return self.n_controls + sum(self.horizon * b.width for b in layout)

    def constraint_layout(self, dtype=None, params=None) -> tuple[_Block, ...]:
        """Owner and width of every constraint group (multipliers are `(T, width)` each,
        stacked group after group, time-major within a group)."""
        dtype = jnp.result_type(float) if dtype is None else dtype
        return tuple(b for b, _ in self._stage_blocks(dtype, params))

    # ---- the Nash problem ---------------------------------------------------------------
    def gnep(self, params: PyTree, dtype=None, *, stagewise: bool = True) -> GNEP:
        """The game as a `GNEP` whose `args` are `(initial_state, params)`.

        `params` here only fixes shapes for the constraint layout; the solve uses the
        `params` passed in `args`. `stagewise=True` (default) linearises the KKT
        conditions stage by stage (`StagewiseStructure`, about 3 times faster than the
        generic Hessian-vector products of `stagewise=False`, same numbers).
        """
        dtype = jnp.result_type(float) if dtype is None else dtype
        blocks = self._stage_blocks(dtype, params)
        x_t = tuple(jax.ShapeDtypeStruct((d,), dtype) for d in self.state_dims)
        u_t = tuple(jax.ShapeDtypeStruct((d,), dtype) for d in self.control_dims)
        for i, p in enumerate(self.players):
            c = _eval_stage_fn(p.cost, f"player {i}'s stage cost", x_t, u_t, params)
            if getattr(c, "shape", None) != ():
                raise ValueError(
                    f"TrajectoryGame: player {i}'s stage cost must return a scalar, got shape "
                    f"{getattr(c, 'shape', c)}"
                )
        owner = []
        for block, _ in blocks:
            owner += [block.owner] * (self.horizon * block.width)
        lows, highs = [], []
        for player in self.players:
            lo, hi = (np.asarray(b) for b in player.control_bounds)
            lows.append(np.tile(lo, self.horizon))
            highs.append(np.tile(hi, self.horizon))
        fns = tuple(fn for _, fn in blocks)
        sizes = tuple(self.horizon * d for d in self.control_dims)
        primal_owner = tuple(int(p) for p in np.repeat(np.arange(self.n_players), sizes))
        structure = None
        if stagewise:
            structure = StagewiseStructure(
                primal_owner=primal_owner,
                dual_owner=tuple(owner),
                game=self,
                fns=fns,
                block_owner=tuple(b.owner for b, _ in blocks),
                block_width=tuple(b.width for b, _ in blocks),
            )
        return GNEP(
            sizes=sizes,
            fn=_Evaluate(self, fns),
            constraint_owner=tuple(owner),
            lower=jnp.asarray(np.concatenate(lows), dtype=dtype),
            upper=jnp.asarray(np.concatenate(highs), dtype=dtype),
            kkt_structure=structure,
        )

    def solve(
        self,
        initial_state: Float[Array, " nx"],
        params: PyTree,
        *,
        warm_start: GameSolution | Array | None = None,
        solver: SemismoothNewton | None = None,
    ) -> GameSolution:
        """Solve for an open-loop Nash equilibrium from `initial_state` (see `solve_game`)."""
        return solve_game(self, initial_state, params, warm_start=warm_start, solver=solver)


class _Evaluate(eqx.Module):
    """`(costs (N,), constraints (m,))` of a flat control vector, from one rollout."""

    game: TrajectoryGame
    fns: tuple

    def __call__(self, u_flat, args):
        x0, params = args
        traj = self.game.rollout(x0, u_flat)
        xs = tuple(s[1:] for s in traj.states)  # states at t = 1..T
        us = traj.controls
        costs = jnp.stack(
            [
                jnp.sum(jax.vmap(lambda x_t, u_t, p=p: p.cost(x_t, u_t, params))(xs, us))
                for p in self.game.players
            ]
        )
        rows = [
            jax.vmap(lambda x_t, u_t, fn=fn: fn(x_t, u_t, params))(xs, us).reshape(-1)
            for fn in self.fns
        ]
        g = jnp.concatenate(rows) if rows else jnp.zeros((0,), dtype=u_flat.dtype)
        return costs, g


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
    """
    params = as_param_arrays(params, "solve_game")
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
            f"solve_game: warm start has shape {z.shape}, expected ({n + problem.m},) "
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
) -> GameSolution:
    """Solve `B` instances of one game (batched initial states and parameters).

    Like `jax.vmap(solve_game)` but with a work queue of `slots` solves in flight (default
    `min(B, 32)`): a converged instance frees its slot for the next, so a few hard
    instances do not make every instance iterate as long as they do. `warm_starts` is
    `(B, n_controls + m)` (e.g. `jax.vmap(GameSolution.shifted)(previous)`). Returns a
    batched `GameSolution`; members with bad values are flagged `invalid_input`.
    `accept` is the selection rule of `solve_game`.
    `structure=DenseStructure()` trades speed for robustness (Levenberg-Marquardt steps
    on the full KKT system; used to rescue failed solves). Array-like leaves of `params`
    are converted to JAX arrays first (see `solve_game`).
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
                f"got shape {getattr(leaf, 'shape', ())}"
            )
    if warm_starts is not None:
        warm_starts = jnp.asarray(warm_starts)
    return _solve_games(game, x0, params, warm_starts, slots, solver, structure, accept)


@eqx.filter_jit
def _solve_games(game, x0, params, z, slots, solver, structure, accept) -> GameSolution:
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
    )
    traj = jax.vmap(game.rollout)(x0, sol.x)
    layout = tuple((b.owner, b.width) for b in game.constraint_layout(x0.dtype, one))
    return GameSolution(trajectory=traj, multipliers=sol.multipliers, mcp=sol.mcp, layout=layout)
