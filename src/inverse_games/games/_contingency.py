"""Contingency games (Peters et al., "Contingency Games for Multi-Agent Interaction",
RA-L 2024), assembled from any ordinary `TrajectoryGame`.

`K` weighted hypotheses `theta_k` about the other players' parameters. The ego (player
0) plans one trajectory branch per hypothesis; all branches share their controls for the
first `t_b` steps (the branching time: the ego cannot act on what it will only learn
later), then each branch has its own. The ego minimises the weighted sum of its branch
costs, `sum_k w_k J_0(branch k; theta_k)`, under its constraints in every branch; in
branch `k` every other player plays its best response with parameters `theta_k`.

Risk (`ContingencyParams.risk`, `lambda > 0`): the expected cost of every stage is
replaced by its entropic risk over the hypotheses,
`(1 / lambda) log sum_k w_k exp(lambda c_k,t)` (`c_k,t`: the ego's stage cost in branch
`k`). It lies between the expected stage cost (`lambda -> 0`) and the worst branch's
(`lambda -> inf`), and is convex where the stage costs are. Why: the expected cost scales
a branch's collision penalty by that branch's weight, so a hypothesis of weight 0.3 gets
30% of the penalty; the risk measure weighs the branches by `w_k exp(lambda c_k,t)`
instead, so a branch that is costly now (a near miss) counts more than its probability. The
result is again a `TrajectoryGame` (so the same MCP machinery solves it, batched and
warm-started, and differentiates it), whose players are

    0:                       the ego, state (x_0^1 .. x_0^K, s), controls (u_0^1 .. u_0^K)
    1 + k (N - 1) + (j - 1):  player j >= 1 in branch k.

How the sharing is exact with controls as the only decision variables: the ego's state
carries a countdown `s` (steps left before branching, `s_0 = t_b`, `s' = s - 1`); while
`s > 0` every branch is driven by branch 0's control, and branch `k >= 1`'s own controls
of those steps are unused, pinned to zero by a decoupled quadratic `unused_weight |u|^2`
(without it they would have a zero row in the Newton system). The branching time enters
through the initial state, so one compilation serves every `t_b` in `0..T`.

Constraints of the ego that read only its own state and controls (lane keeping, speed
bounds) would be the *same* rows in every branch during the shared steps: duplicated
active rows make the KKT Jacobian singular. They are kept in branch 0 only (branch
`k >= 1` gets a constant, inactive row there); which constraints qualify is decided
from the constraint function's jaxpr (which inputs its outputs depend on). Constraints
that read other players differ between branches and are kept in all of them.

A game's shared constraints (owner -1) are shared within each branch. Note: the ego's
cost in branch `k` is scaled by `w_k` while the shared multiplier enters every player
alike, so with shared constraints the per-branch equilibrium is not exactly the ordinary
game's variational one (with only private constraints and penalties, as in the paper's
intersection, it is).
"""

from __future__ import annotations

from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, PyTree

from ._branches import (
    _AllBranches,
    _BranchedDynamics,
    _Branches,
    _EgoCost,
    _EgoRows,
    _hypothesis,
    _InBranch,
)
from ._params import ContingencySpec
from ._trajectory_game import Player, Trajectory, TrajectoryGame


class ContingencyParams(eqx.Module):
    """Parameters of a contingency game.

    Attributes:
        weights: `(K,)` hypothesis probabilities (non-negative, summing to one within
            `1e-6`; `solve_game` refuses others, or flags them `invalid_input` where
            traced); differentiable.
        params: the base game's parameters of every hypothesis, each leaf `(K, ...)`;
            differentiable.
        risk: the ego's risk aversion `lambda >= 0` (scalar, 1 / cost units; see the
            module docstring): `None` (default) or 0 is the expected cost, the paper's.
            A parameter rather than a setting, so that one compilation serves every
            value; differentiable.
    """

    weights: Float[Array, " K"]
    params: PyTree
    risk: Float[Array, ""] | None = None


class ContingencyGame(eqx.Module):
    """A `K`-hypothesis contingency game over the ordinary game `base` (ego = player 0).

    Attributes:
        base: the ordinary game (any players, costs and constraints).
        hypotheses: `K >= 1`.
        unused_weight: weight of the decoupled quadratic that pins the unused controls
            of branches `k >= 1` during shared steps to zero (does not change the
            solution; only the conditioning of those rows).
        shared_plan: the branching time is the horizon, for good: the ego has one plan
            for every hypothesis (the authors' setting) and the assembled game keeps a
            single copy of the ego (its state, controls, and own-state rows), with no
            countdown. Same solution as `t_b = T` of the branched game, with 90 instead
            of 120 unknowns on the intersection; `initial_state` then takes no branching
            time.

    Use `game` (the assembled `TrajectoryGame`, params `ContingencyParams`) with
    `solve_game` / `solve_games`, `initial_state` to build its initial state, and
    `branches` to read the per-hypothesis trajectories of a solution.
    """

    base: TrajectoryGame
    hypotheses: int = eqx.field(static=True)
    unused_weight: float = 1.0
    shared_plan: bool = eqx.field(default=False, static=True)

    def __check_init__(self):
        if self.hypotheses < 1:
            raise ValueError(f"ContingencyGame: hypotheses must be >= 1, got {self.hypotheses}")
        if not self.unused_weight > 0:
            raise ValueError(
                f"ContingencyGame: unused_weight must be > 0, got {self.unused_weight}"
            )

    @property
    def _branches(self) -> _Branches:
        return _Branches(
            hypotheses=self.hypotheses,
            n_players=self.base.n_players,
            ego_state=self.base.state_dims[0],
            ego_control=self.base.control_dims[0],
            branched=not self.shared_plan,
        )

    @property
    def game(self) -> TrajectoryGame:
        """The assembled game (players as in the module docstring)."""
        base, b, K = self.base, self._branches, self.hypotheses
        ego = base.players[0]
        if self.shared_plan:
            first = Player(
                dynamics=ego.dynamics,
                cost=_EgoCost(ego.cost, b, self.unused_weight),
                constraints=None
                if ego.constraints is None
                else _EgoRows(ego.constraints, (), (), b),
                state_bounds=ego.state_bounds,
                control_bounds=ego.control_bounds,
            )
            return self._assemble(first)
        dyn = _BranchedDynamics(
            base=ego.dynamics,
            branches=b,
            state_dim=K * b.ego_state + 1,
            control_dim=K * b.ego_control,
        )
        lo, hi = ego.state_bounds
        lower = tuple((i, v) for i, v in enumerate(lo) if np.isfinite(v))
        upper = tuple((i, v) for i, v in enumerate(hi) if np.isfinite(v))
        has_rows = ego.constraints is not None or lower or upper
        first = Player(
            dynamics=dyn,
            cost=_EgoCost(ego.cost, b, self.unused_weight),
            constraints=_EgoRows(ego.constraints, lower, upper, b) if has_rows else None,
            control_bounds=tuple(np.tile(np.asarray(v), K) for v in ego.control_bounds),
        )
        return self._assemble(first)

    def _assemble(self, first: Player) -> TrajectoryGame:
        base, b, K = self.base, self._branches, self.hypotheses
        players = [first]
        for k in range(K):
            for j in range(1, base.n_players):
                p = base.players[j]
                players.append(
                    Player(
                        dynamics=p.dynamics,
                        cost=_InBranch(p.cost, b, k),
                        constraints=None
                        if p.constraints is None
                        else _InBranch(p.constraints, b, k),
                        state_bounds=p.state_bounds,
                        control_bounds=p.control_bounds,
                    )
                )
        shared = None
        if base.shared_constraints is not None:
            shared = _AllBranches(tuple(_InBranch(base.shared_constraints, b, k) for k in range(K)))
        return TrajectoryGame(
            players=tuple(players),
            horizon=base.horizon,
            shared_constraints=shared,
            param_spec=ContingencySpec(K, base.param_spec),
        )

    def initial_state(
        self, state: Float[Array, " nx"], branching_time: int | Array | None = None
    ) -> Float[Array, " nx_c"]:
        """The assembled game's initial state from the base game's joint state `(nx,)`:
        the ego's state in every branch, the countdown `t_b` (steps `0..T`; `0` gives
        independent branches, `T` one shared ego plan), every other player's state in
        every branch. With `shared_plan`: the ego's state once, no `branching_time`.
        Acts on one state; vmap for batches."""
        base, K = self.base, self.hypotheses
        parts = base.split_state(jnp.asarray(state))
        if self.shared_plan:
            if branching_time is not None:
                raise ValueError("ContingencyGame(shared_plan=True) takes no branching time")
            out = [parts[0]]
        else:
            if branching_time is None:
                raise ValueError("ContingencyGame.initial_state: give the branching time")
            tb = jnp.asarray(branching_time, dtype=parts[0].dtype).reshape(1)
            out = [jnp.tile(parts[0], K), tb]
        for _ in range(K):
            out.extend(parts[1:])
        return jnp.concatenate(out)

    def branches(self, trajectory: Trajectory) -> Trajectory:
        """The base game's trajectories of every branch (leading axis `K`): states
        `(K, T + 1, nx_i)` and controls `(K, T, nu_i)`, the ego's being the controls that
        drive each branch (branch 0's during the shared steps). Acts on one solution."""
        b, K = self._branches, self.hypotheses
        ego_x = trajectory.states[0]
        if self.shared_plan:
            states = [jnp.broadcast_to(ego_x, (K,) + ego_x.shape)]
            u = trajectory.controls[0]
            controls = [jnp.broadcast_to(u, (K,) + u.shape)]
        else:
            countdown = ego_x[:-1, -1]  # before each step
            ego_states = ego_x[:, :-1].reshape(-1, K, b.ego_state).transpose(1, 0, 2)
            ego_u = jax.vmap(b.ego_controls)(trajectory.controls[0], countdown > 0.5)
            states = [ego_states]
            controls = [ego_u.transpose(1, 0, 2)]
        for j in range(1, self.base.n_players):
            states.append(jnp.stack([trajectory.states[b.player(k, j)] for k in range(K)]))
            controls.append(jnp.stack([trajectory.controls[b.player(k, j)] for k in range(K)]))
        return Trajectory(states=tuple(states), controls=tuple(controls))

    def accept(self, rule: Callable[[Trajectory, PyTree], Array]) -> Callable:
        """A base-game selection rule (`scenario.admissible`) for the assembled game:
        a solution is admissible when every branch is, with its own hypothesis."""
        return _AcceptBranches(self, rule)


class _AcceptBranches(eqx.Module):
    game: ContingencyGame
    rule: Callable

    def __call__(self, trajectory, cparams):
        per = self.game.branches(trajectory)
        ok = [
            self.rule(
                Trajectory(
                    states=tuple(s[k] for s in per.states),
                    controls=tuple(u[k] for u in per.controls),
                ),
                _hypothesis(cparams.params, k),
            )
            for k in range(self.game.hypotheses)
        ]
        return jnp.all(jnp.stack(ok))
