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
from typing import TYPE_CHECKING

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, PyTree

from ..solver import SemismoothNewton
from ._dynamics import AbstractDynamics
from ._gnep import GNEP
from ._params import AbstractParamSpec, as_param_spec
from ._stagewise import StagewiseStructure

if TYPE_CHECKING:
    from ._solve import GameSolution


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
    stage constraints `shared_constraints(states_t, controls_t, params) -> (k,)`.

    `param_spec` declares what the params look like: a shape tuple (one array, e.g.
    `(2, 2)`), an example pytree (arrays or `jax.ShapeDtypeStruct`s) or an
    `AbstractParamSpec`. `solve_game` / `solve_games` then refuse params of other shapes,
    also under `jax.jit` (JAX would clamp indices and broadcast, and solve another game);
    `None` (default): params are not checked beyond what the stage functions accept."""

    players: tuple[Player, ...]
    horizon: int = eqx.field(static=True)
    shared_constraints: Callable | None = None
    param_spec: AbstractParamSpec | None = eqx.field(default=None, converter=as_param_spec)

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
        from ._solve import solve_game  # _solve imports this module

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
