"""The maximum-likelihood planners' projected-gradient descent on a window's mismatch
(`window_loss`; `_mle.MaximumLikelihood` drives it step by step)."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from ..games import solve_games
from ..scenarios import AbstractScenario
from ..solver import SemismoothNewton
from ._solver import PLAN_SOLVER


def window_loss(
    goals: Float[Array, "E d"],
    scenario: AbstractScenario,
    known: Float[Array, "E P"],
    first: Float[Array, "E nx"],
    seen: Float[Array, "E T nx"],
    warm: Float[Array, "E n_z"],
    solver: SemismoothNewton = PLAN_SOLVER,
):
    """Total squared observation mismatch of `E` windows, differentiable in `goals`.

    Returns `(total, (per_episode (E,), solution))`: `per_episode[e]` is
    `sum((observe(x_hat) - observe(seen))^2)` over the window's `T` steps and the
    observation's components (raw units squared), 0 where the solve failed (masked, and
    its gradient is zero). `total` is their sum, so its gradient's row `e` is episode
    `e`'s own gradient (the episodes do not interact).
    """
    params = jax.vmap(scenario.with_hidden)(known, goals)
    sol = solve_games(
        scenario.game(),
        first,
        params,
        warm_starts=warm,
        solver=solver,
        accept=scenario.admissible,
    )
    predicted = jnp.concatenate(sol.states, axis=-1)[:, 1:]  # x_hat_1 .. x_hat_T
    y_hat = jax.vmap(scenario.observe)(predicted)
    y = jax.vmap(scenario.observe)(seen)
    # Zeroed where the solve failed, so no garbage of a failed solve enters the gradient.
    r = jnp.where(sol.converged[:, None, None], y_hat - y, 0.0)
    per_episode = jnp.sum(r**2, axis=(1, 2))
    return jnp.sum(per_episode), (per_episode, sol)


class _Descent(eqx.Module):
    """State of one simulation step's descent (`E` episodes)."""

    estimate: Float[Array, "E d"]
    warm: Float[Array, "E n_z"]  # the latest converged window equilibrium
    active: Bool[Array, " E"]
    iterations: Int[Array, " E"]
    steps: Int[Array, " E"]
    failures: Int[Array, " E"]
    loss: Float[Array, " E"]


@eqx.filter_jit
def _gradient_step(scenario, solver, rates, known, first, seen, state: _Descent) -> _Descent:
    # One compilation serves every gradient step, simulation step and episode, and (the
    # rates being traced) every learning rate, clip and tolerance.
    # Every member is solved (a batched solve cannot skip one): a stopped episode is
    # re-solved from its own equilibrium at an unchanged estimate (0-1 iterations), a
    # failed one fails again; their results are ignored and their iterations not counted.
    learning_rate, clip, tolerance = rates
    grad_fn = jax.value_and_grad(window_loss, has_aux=True)
    (_, (per, sol)), grad = grad_fn(
        state.estimate, scenario, known, first, seen, state.warm, solver
    )
    lo, hi = (jnp.asarray(b, state.estimate.dtype) for b in scenario.hidden_box)
    step = learning_rate * jnp.clip(grad, -clip, clip)
    proposal = jnp.clip(state.estimate - step, lo, hi)
    small = jnp.linalg.norm(proposal - state.estimate, axis=-1) < tolerance
    ok = sol.converged
    take = state.active & ok & ~small
    return _Descent(
        estimate=jnp.where(take[:, None], proposal, state.estimate),
        warm=jnp.where((state.active & ok)[:, None], sol.mcp.z, state.warm),
        # Converged, stopped and failed episodes are done for this simulation step.
        active=take,
        iterations=state.iterations + jnp.where(state.active, sol.iterations, 0),
        steps=state.steps + take,
        failures=state.failures + (state.active & ~ok),
        loss=jnp.where(state.active & ok, per, state.loss),
    )


MIN_BUCKET = 8  # smaller batches are not worth a compilation of their own


def _bucket(active: int, n_ep: int) -> int:
    """The batch a gradient step runs on: all `n_ep` episodes, or the smallest of
    `n_ep // 2`, `n_ep // 4` (at least `MIN_BUCKET`) that holds the `active` ones. Why:
    late in a simulation step's descent most episodes have stopped, but a batched step
    still solves and differentiates every member; two smaller sizes bound the extra
    compilations."""
    for size in (n_ep // 4, n_ep // 2):
        if MIN_BUCKET <= size and active <= size:
            return size
    return n_ep


@eqx.filter_jit
def _compact_step(scenario, solver, rates, known, first, seen, state: _Descent, size: int):
    """`_gradient_step` on the `size` episodes listed first by `active` (every active
    one, padded with stopped ones whose results are unchanged), scattered back."""
    idx = jnp.argsort(~state.active, stable=True)[:size]
    take = lambda a: a[idx]  # noqa: E731
    sub = _gradient_step(
        scenario,
        solver,
        rates,
        known[idx],
        first[idx],
        seen[idx],
        jax.tree_util.tree_map(take, state),
    )
    return jax.tree_util.tree_map(lambda full, part: full.at[idx].set(part), state, sub)
