"""Equilibrium selection by the other players' observed motion (`BPinE.equilibria =
"observed"`).

A crossing has two equilibria for the same beliefs: the ego goes first and the opponent
yields, or the other way round. The opponent plays its own game, warm-started from its
own last plan, so it can be in the other one than the ego's warm-started solve: both then
go first. This was the main failure of the belief planners in S1 (the opponent turns left
and passes first): in 10 of 12 collisions of the paper's B-PinE the ego went first, with a
belief that was right.

The remedy asks which equilibrium the others are playing. Each step solves the
contingency game twice: from the ego's tracked warm start (its last solution shifted, as
always) and from a second, alternative chain. The alternative is restarted with the
ego braking (`scenario.brake` rolled out over the horizon; everything else zero) whenever
it has merged with the tracked chain (their first ego controls within `1e-3`) or failed,
and is warm-started from its own last solution otherwise. Of the two solutions the
planner executes the one whose predicted next state of the other players (the first
step of each branch, weighted by the hypotheses' weights, seen through
`scenario.observe`) is closer to their observed motion continued for one step
(`2 x_t - x_{t-1}`: equilibrium controls change smoothly, so the step just seen is the
best guess of the next one when nothing else is known). The chain it executes becomes
the tracked one.

Cost: a second warm-started solve per step, and a cold one after every restart.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp

MERGED = 1e-3  # first ego controls this close: the two chains found the same equilibrium


def braking_start(scenario, n_z: int, state, dtype, copies: int = 1):
    """A flat MCP start `(n_z,)` from the joint state `(nx,)`: the ego's controls those of
    braking (`scenario.brake` rolled out over the horizon with the game's dynamics), every
    other entry zero. The ego's controls come first in the contingency game's `z`, one
    copy per branch at every step (`copies`: 1 for the shared plan, `K` when branched)."""
    game = scenario.game()

    def step(x, _):
        u = scenario.brake(x)
        return game.step(x, u), u[: game.control_dims[0]]

    _, ego = jax.lax.scan(step, state, None, length=game.horizon)  # (T, nu_0)
    ego = jnp.tile(ego, (1, copies))
    z = jnp.zeros((n_z,), dtype)
    return z.at[: ego.size].set(ego.reshape(-1).astype(dtype))


def _others_next(scenario, cgame, sol, weights, cont):
    """Per episode, the observation distance between the solution's predicted next state
    of the other players (each branch's, ego part taken from `cont`) and `cont`, weighted
    by the hypotheses' weights: `(E,)`."""
    branches = jax.vmap(cgame.branches)(sol.trajectory)
    ego_dim = scenario.game().state_dims[0]
    others = jnp.concatenate([s[:, :, 1] for s in branches.states[1:]], axis=-1)  # (E, K, .)
    ego = jnp.broadcast_to(cont[:, None, :ego_dim], others.shape[:2] + (ego_dim,))
    pred = jnp.concatenate([ego, others], axis=-1)  # (E, K, nx)
    seen = jax.vmap(scenario.observe)(cont[:, None])  # (E, 1, k)
    guess = jax.vmap(jax.vmap(lambda x: scenario.observe(x[None])))(pred)  # (E, K, 1, k)
    err = jnp.linalg.norm((guess[:, :, 0] - seen), axis=-1)  # (E, K)
    return jnp.sum(weights * err, axis=-1)


@eqx.filter_jit
def alternative_starts(planner, warm_alt, restart, states):
    """The alternative chain's starts `(E, n_z)`: braking where `restart`, else `warm_alt`."""
    n_z, scenario = warm_alt.shape[1], planner.scenario
    copies = planner.assembled.control_dims[0] // scenario.game().control_dims[0]
    brake = jax.vmap(lambda x: braking_start(scenario, n_z, x, warm_alt.dtype, copies))(states)
    return jnp.where(restart[:, None], brake, warm_alt)


@eqx.filter_jit
def select(planner, sol_a, sol_b, weights, prev, now, seen):
    """Of the tracked chain's solution `sol_a` and the alternative's `sol_b` (batched
    `(E, ...)`), the executed one and the other, member by member, and whether the
    alternative chain restarts from braking at the next step `(E,)`. `weights` `(E, K)`
    are the hypotheses' weights, `prev` and `now` `(E, nx)` the last two observed joint
    states, `seen` whether there were two (not at the first step)."""
    cgame, scenario = planner.contingency, planner.scenario
    cont = 2 * now - prev
    err_a = _others_next(scenario, cgame, sol_a, weights, cont)
    err_b = _others_next(scenario, cgame, sol_b, weights, cont)
    ok_a, ok_b = sol_a.converged, sol_b.converged
    take_b = seen & ok_b & (~ok_a | (err_b < err_a))

    def pick(choose_b):
        def leaf(a, b):
            if not eqx.is_array(a):
                return a
            return jnp.where(choose_b.reshape((-1,) + (1,) * (a.ndim - 1)), b, a)

        return jax.tree_util.tree_map(leaf, sol_a, sol_b)

    executed, other = pick(take_b), pick(~take_b)
    ego_a = sol_a.trajectory.controls[0][:, 0]
    ego_b = sol_b.trajectory.controls[0][:, 0]
    merged = jnp.linalg.norm(ego_a - ego_b, axis=-1) < MERGED
    return executed, other, take_b, merged | ~other.converged
