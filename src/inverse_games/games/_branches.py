"""The pieces a `ContingencyGame` is assembled from: the index arithmetic of its branches,
the ego's branched dynamics and cost (expected or entropic risk over the hypotheses), and
the per-branch stage functions and rows (see `_contingency` for the construction)."""

from __future__ import annotations

from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
from jax.extend.core import Literal
from jaxtyping import Array, Bool, PyTree

from ._dynamics import AbstractDynamics


def _hypothesis(params: PyTree, k: int) -> PyTree:
    return jax.tree_util.tree_map(lambda a: a[k], params)


class _Branches(eqx.Module):
    """Index arithmetic between the assembled game's players and the base game's."""

    hypotheses: int = eqx.field(static=True)
    n_players: int = eqx.field(static=True)
    ego_state: int = eqx.field(static=True)
    ego_control: int = eqx.field(static=True)
    branched: bool = eqx.field(default=True, static=True)

    def player(self, k: int, j: int) -> int:
        """Assembled index of base player `j >= 1` in branch `k`."""
        return 1 + k * (self.n_players - 1) + (j - 1)

    def shared_after(self, countdown: Array) -> Bool[Array, ""]:
        """Whether a step was a shared one, from the countdown *after* it (`s_{t+1}`)."""
        return countdown > -0.5

    def ego_controls(self, u: Array, shared: Array) -> Array:
        """`(K, nu_0)` controls driving each branch: branch 0's while shared."""
        u = u.reshape(self.hypotheses, self.ego_control)
        return jnp.where(shared, jnp.broadcast_to(u[0], u.shape), u)

    def view(self, states, controls, k: int):
        """Branch `k` of the assembled stage arguments, as the base game's
        `(states_t, controls_t)` tuples, and whether the step was shared."""
        ego = states[0]
        if self.branched:
            shared = self.shared_after(ego[-1])
            x0 = ego[k * self.ego_state : (k + 1) * self.ego_state]
            u0 = self.ego_controls(controls[0], shared)[k]
        else:  # one plan for every branch
            shared = jnp.ones((), bool)
            x0, u0 = ego, controls[0]
        xs = (x0,) + tuple(states[self.player(k, j)] for j in range(1, self.n_players))
        us = (u0,) + tuple(controls[self.player(k, j)] for j in range(1, self.n_players))
        return xs, us, shared


class _BranchedDynamics(AbstractDynamics):
    """The ego's `K` branches and the countdown, as one player's dynamics."""

    base: AbstractDynamics
    branches: _Branches
    state_dim: int = eqx.field(static=True)
    control_dim: int = eqx.field(static=True)

    def __call__(self, x, u):
        b = self.branches
        countdown = x[-1]
        us = b.ego_controls(u, countdown > 0.5)
        xs = x[:-1].reshape(b.hypotheses, b.ego_state)
        nxt = jax.vmap(self.base)(xs, us)
        return jnp.concatenate([nxt.reshape(-1), (countdown - 1.0)[None]])


class _EgoCost(eqx.Module):
    base: Callable
    branches: _Branches
    unused_weight: float

    def __call__(self, states, controls, cparams):
        b = self.branches
        costs = []
        for k in range(b.hypotheses):
            xs, us, _ = b.view(states, controls, k)
            costs.append(self.base(xs, us, _hypothesis(cparams.params, k)))
        costs = jnp.stack(costs)
        total = jnp.dot(cparams.weights, costs)
        if cparams.risk is not None:
            total = _entropic(costs, cparams.weights, cparams.risk, total)
        if not b.branched:
            return total
        # Branch k >= 1's own controls of a shared step drive nothing: pin them to zero.
        shared = b.shared_after(states[0][-1])
        unused = jnp.sum(controls[0].reshape(b.hypotheses, b.ego_control)[1:] ** 2)
        return total + jnp.where(shared, self.unused_weight * unused, 0.0)


def _entropic(costs, weights, risk, expected):
    """`(1 / risk) log sum_k w_k exp(risk c_k)`, the expected cost where `risk <= 0`."""
    on = risk > 0
    lam = jnp.where(on, risk, 1.0)  # no division by zero in the branch not taken
    return jnp.where(on, jax.nn.logsumexp(lam * costs, b=weights) / lam, expected)


class _InBranch(eqx.Module):
    """A base-game stage function (player `j`'s cost or private constraints, or the
    shared constraints) evaluated in branch `k`, with hypothesis `k`'s parameters."""

    base: Callable
    branches: _Branches
    k: int = eqx.field(static=True)

    def __call__(self, states, controls, cparams):
        xs, us, _ = self.branches.view(states, controls, self.k)
        return self.base(xs, us, _hypothesis(cparams.params, self.k))


class _AllBranches(eqx.Module):
    """Rows of a per-branch constraint for every branch, concatenated."""

    rows: tuple[_InBranch, ...]

    def __call__(self, states, controls, cparams):
        return jnp.concatenate([r(states, controls, cparams) for r in self.rows])


class _EgoRows(eqx.Module):
    """The ego's private constraints and finite state bounds, in every branch; rows that
    read only the ego's own state and controls are kept in branch 0 during shared steps
    (constant 1, inactive, in the other branches)."""

    base: Callable | None
    lower: tuple[tuple[int, float], ...] = eqx.field(static=True)
    upper: tuple[tuple[int, float], ...] = eqx.field(static=True)
    branches: _Branches

    def __call__(self, states, controls, cparams):
        b = self.branches
        own_only = self.base is not None and _reads_only_player0(
            self.base, states, controls, _hypothesis(cparams.params, 0), b
        )
        out = []
        for k in range(b.hypotheses):
            xs, us, shared = b.view(states, controls, k)
            if self.base is not None and not (k > 0 and own_only and not b.branched):
                rows = self.base(xs, us, _hypothesis(cparams.params, k))
                out.append(jnp.where(shared, 1.0, rows) if (k > 0 and own_only) else rows)
            if not b.branched:
                continue  # the state bounds are the ego player's own (not repeated)
            x = xs[0]
            bounds = [x[i] - v for i, v in self.lower] + [v - x[i] for i, v in self.upper]
            if bounds:
                rows = jnp.stack(bounds)
                out.append(jnp.where(shared, 1.0, rows) if k > 0 else rows)
        if not out:  # a shared plan whose only rows are own-state rows of branch 0 ...
            return jnp.zeros((0,), states[0].dtype)
        return jnp.concatenate(out)


def _reads_only_player0(fn, states, controls, params, branches: _Branches) -> bool:
    """Whether `fn(states_t, controls_t, params)` of the base game depends on nothing
    but player 0's state and controls (read from its jaxpr at trace time; conservative:
    any primitive is taken to mix all its inputs)."""

    def spec(a):
        return jax.ShapeDtypeStruct(jnp.shape(a), jnp.result_type(a))

    b, n = branches, branches.n_players
    xs, us, _ = b.view(states, controls, 0)
    flat, tree = jax.tree_util.tree_flatten(jax.tree_util.tree_map(spec, (xs, us, params)))
    jaxpr = jax.make_jaxpr(lambda *leaves: fn(*jax.tree_util.tree_unflatten(tree, leaves)))(
        *flat
    ).jaxpr
    deps = {v: {i} for i, v in enumerate(jaxpr.invars)}
    for eqn in jaxpr.eqns:
        used = set()
        for v in eqn.invars:
            if not isinstance(v, Literal):
                used |= deps.get(v, set())
        for v in eqn.outvars:
            deps[v] = used
    reached = set()
    for v in jaxpr.outvars:
        if not isinstance(v, Literal):
            reached |= deps.get(v, set())
    return reached <= {0, n}  # leaf 0: player 0's state, leaf n: its controls
