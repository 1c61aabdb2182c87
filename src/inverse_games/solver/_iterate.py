"""Running one problem to convergence with the semismooth Newton method of `_newton`.

`iterate` starts from `init_state`, loops `step` (applying a restart in the same
iteration when the fallback has scheduled one, `restart_if_pending`) until the member is
done or the iteration limit is reached, optionally reusing the smooth Jacobian in the
local phase (`SemismoothNewton.jacobian_reuse`), and returns `finalize`'s snapped
solution. The batched counterpart, a work queue of such members, is
`_queue.iterate_queue`.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax import lax

from ._fallback import apply_restart
from ._newton import SemismoothNewton, finalize, init_state, step
from ._solution import MCPSolution
from ._state import State as _State
from ._structure import AbstractStructure


def restart_if_pending(fn, theta, lower, upper, solver, s: _State) -> _State:
    """`apply_restart` under a real branch (one problem: no cost unless one is due)."""
    return lax.cond(s.pending, lambda: apply_restart(fn, theta, lower, upper, solver, s), lambda: s)


def iterate(
    fn,
    theta,
    lower: jax.Array,
    upper: jax.Array,
    z0: jax.Array,
    valid: jax.Array,
    solver: SemismoothNewton,
    structure: AbstractStructure,
    accept=None,
) -> MCPSolution:
    """Run the Newton iteration from `z0`; `valid` is False for rejected input."""
    state = init_state(fn, theta, lower, upper, z0, valid, solver)

    def cond(c):
        s = c[0]
        return ~s.done & (s.iterations < solver.max_iterations)

    if solver.jacobian_reuse == 1:

        def body(c):
            s = step(fn, theta, lower, upper, solver, structure, c[0], accept=accept)
            return (restart_if_pending(fn, theta, lower, upper, solver, s),)

        (state,) = lax.while_loop(cond, body, (state,))
    else:
        # Shamanskii-type, in the local phase only: near the solution (residual below
        # `projection_radius`) the smooth Jacobian dF/dz is kept for up to
        # `jacobian_reuse` consecutive full steps (the Fischer-Burmeister weights and the
        # factorisation are always fresh); any damped step forces a new one, and the
        # global phase is exactly the plain method's.
        jac0 = jax.tree_util.tree_map(
            jnp.zeros_like, jax.eval_shape(lambda z: structure.linearise(fn, z, theta), z0)
        )

        def body(c):
            s, jac, age = c
            fresh = (
                (age >= solver.jacobian_reuse)
                | (s.step_size < 1)
                | (s.residual > solver.projection_radius)
            )
            jac = lax.cond(fresh, lambda: structure.linearise(fn, s.z, theta), lambda: jac)
            age = jnp.where(fresh, 1, age + 1)
            stepped = step(fn, theta, lower, upper, solver, structure, s, jac=jac, accept=accept)
            stepped = restart_if_pending(fn, theta, lower, upper, solver, stepped)
            return stepped, jac, age

        state, _, _ = lax.while_loop(
            cond, body, (state, jac0, jnp.array(solver.jacobian_reuse, jnp.int32))
        )
    return finalize(fn, theta, lower, upper, solver, state)
