"""Globalised semismooth Newton method on the Fischer-Burmeister system.

De Luca, Facchinei & Kanzow (1996), "A semismooth equation approach to the solution of
nonlinear complementarity problems", extended to box bounds (Billups 1995): solve
`Phi(z) = 0` with Newton steps `H d = -Phi`, `H` in the B-Jacobian of `Phi`, globalised by
a nonmonotone Armijo line search on the merit `psi = |Phi|^2 / 2` (Grippo, Lampariello &
Lucidi 1986: sufficient decrease relative to the largest merit of the last `memory`
iterations); whenever the Newton direction is not a sufficient descent direction the
steepest-descent direction `-H^T Phi` replaces it. The nonmonotone rule matters on
trajectory games: in narrow curved valleys of the merit a monotone search shrinks to
tiny steps and stalls. Measured on 256 random intersection instances (bench/solver.py's
distribution): memory 1 (monotone) 2 stalls, 99th percentile 49 iterations; memory 3
1 stall, 35 iterations; memory 10 1 stall but a long tail (99th percentile 103).
Why this method: it is warm-startable (a previous solution is accepted after one residual
evaluation, unlike interior points that must re-centre), handles `+-inf` bounds
componentwise, and converges locally superlinearly at nondegenerate solutions.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from ._fischer_burmeister import fischer_burmeister, natural_residual
from ._solution import RESULTS, MCPSolution
from ._structure import AbstractStructure


class SemismoothNewton(eqx.Module):
    """Configuration of the semismooth Newton MCP solver.

    Attributes:
        atol: tolerance on the infinity norm of the natural residual; `None` picks
            `1e-8` in float64 (PATH's default is 1e-6; Newton's fast local convergence
            makes the extra digits cheap) and `1e-5` in float32.
        max_iterations: Newton iteration limit.
        max_backtracks: line-search halvings per iteration before declaring a stall.
        memory: number of past merit values the nonmonotone line search compares with
            (1 gives the classical monotone Armijo rule).
        projection_radius: below this natural residual, full Newton steps are projected
            onto the box (fast identification of the active bounds).
        jacobian_reuse: use each smooth Jacobian `dF/dz` for up to this many consecutive
            full Newton steps (1: a new one every iteration). Pays off for single solves,
            where forming the Jacobian dominates (measured on the intersection: warm solves
            2.9 -> 2.2 ms, cold 7.8 -> 6.7 ms with 2); under `vmap` both branches of the
            reuse test run, so `jax.vmap(solve_game)` gains nothing, and the batch solvers
            always form a new Jacobian.
        armijo: sufficient-decrease constant of the line search.
        shrink: step-length factor per backtrack.
        descent_rho, descent_power: a Newton direction `d` is used only if
            `grad psi . d <= -descent_rho |d|^descent_power`.
    """

    atol: float | None = eqx.field(default=None, static=True)
    max_iterations: int = eqx.field(default=100, static=True)
    max_backtracks: int = eqx.field(default=30, static=True)
    memory: int = eqx.field(default=3, static=True)
    projection_radius: float = eqx.field(default=1e-2, static=True)
    jacobian_reuse: int = eqx.field(default=2, static=True)
    armijo: float = eqx.field(default=1e-4, static=True)
    shrink: float = eqx.field(default=0.5, static=True)
    descent_rho: float = eqx.field(default=1e-10, static=True)
    descent_power: float = eqx.field(default=2.1, static=True)

    def __check_init__(self):
        if self.atol is not None and not self.atol > 0:
            raise ValueError(f"atol must be positive, got {self.atol}")
        if self.max_iterations < 0:
            raise ValueError(f"max_iterations must be >= 0, got {self.max_iterations}")
        if not 0 < self.shrink < 1:
            raise ValueError(f"shrink must lie in (0, 1), got {self.shrink}")
        if not 0 < self.armijo < 0.5:
            raise ValueError(f"armijo must lie in (0, 0.5), got {self.armijo}")
        if self.memory < 1:
            raise ValueError(f"memory must be >= 1, got {self.memory}")
        if self.jacobian_reuse < 1:
            raise ValueError(f"jacobian_reuse must be >= 1, got {self.jacobian_reuse}")
        if self.max_backtracks < 0:
            raise ValueError(f"max_backtracks must be >= 0, got {self.max_backtracks}")
        if not self.projection_radius >= 0:
            raise ValueError(f"projection_radius must be >= 0, got {self.projection_radius}")
        if not (self.descent_rho >= 0 and self.descent_power > 0):
            raise ValueError("descent_rho must be >= 0 and descent_power > 0")

    def tolerance(self, dtype) -> float:
        if self.atol is not None:
            return float(self.atol)
        dtype = np.dtype(dtype)
        if dtype == np.float64:
            return 1e-8
        if dtype == np.float32:
            return 1e-5
        return float(np.sqrt(np.finfo(dtype).eps))  # half precision: what it can reach


class _State(eqx.Module):
    z: jax.Array
    f: jax.Array
    phi: jax.Array
    psi: jax.Array
    history: jax.Array  # last `memory` merit values (nonmonotone reference)
    residual: jax.Array
    iterations: jax.Array
    result: RESULTS
    done: jax.Array
    step_size: jax.Array  # of the last step (1 for a full Newton step)


def _evaluate(fn, z, theta, lower, upper):
    f = fn(z, theta)
    phi, _, _ = fischer_burmeister(z, f, lower, upper)
    psi = 0.5 * jnp.sum(phi * phi)
    psi = jnp.where(jnp.all(jnp.isfinite(phi)), psi, jnp.inf)
    return f, phi, psi


def init_state(fn, theta, lower, upper, z0, valid, solver: SemismoothNewton) -> _State:
    """Evaluate the initial guess; a valid, already-solved or rejected start is `done`."""
    tol = solver.tolerance(z0.dtype)
    f0, phi0, psi0 = _evaluate(fn, z0, theta, lower, upper)
    res0 = natural_residual(z0, f0, lower, upper)
    finite0 = jnp.isfinite(psi0) & jnp.isfinite(res0)
    result0 = RESULTS.where(
        ~valid,
        RESULTS.invalid_input,
        RESULTS.where(
            ~finite0,
            RESULTS.nonfinite,
            RESULTS.where(res0 <= tol, RESULTS.successful, RESULTS.max_iterations_reached),
        ),
    )
    return _State(
        z=z0,
        f=f0,
        phi=phi0,
        psi=psi0,
        history=jnp.full((solver.memory,), psi0),
        residual=jnp.where(finite0, res0, jnp.inf),
        iterations=jnp.array(0, dtype=jnp.int32),
        result=result0,
        done=~valid | ~finite0 | (res0 <= tol),
        step_size=jnp.zeros((), dtype=z0.dtype),
    )


def step(
    fn, theta, lower, upper, solver: SemismoothNewton, structure, s: _State, live=None, jac=None
) -> _State:
    """One globalised semismooth Newton iteration.

    `live` (default `~s.done`) marks members whose result is used: under `vmap` the line
    search of dead members (finished, or stale queue slots) must not keep the batched
    backtracking loop running.
    """
    live = ~s.done if live is None else live
    tol = solver.tolerance(s.z.dtype)
    jac = structure.linearise(fn, s.z, theta) if jac is None else jac
    _, alpha, beta = fischer_burmeister(s.z, s.f, lower, upper)
    d, grad = structure.newton_direction(jac, alpha, beta, s.phi)
    slope = jnp.dot(grad, d)
    dnorm = jnp.linalg.norm(d)
    good = jnp.all(jnp.isfinite(d)) & (slope <= -solver.descent_rho * dnorm**solver.descent_power)
    d = jnp.where(good, d, -grad)
    slope = jnp.where(good, slope, -jnp.dot(grad, grad))
    reference = jnp.max(s.history)

    def armijo_ok(t, psi_t):
        return psi_t <= reference + solver.armijo * t * slope

    # Near a solution the full step is projected onto the box, which identifies the active
    # bounds at once (measured: warm-started receding-horizon solves need 3 instead of 5
    # iterations). Far from it, projecting slows the global phase on hard instances
    # (90th percentile of iterations 40 instead of 25), so it is not done there.
    t1 = jnp.ones((), dtype=s.z.dtype)
    local = s.residual <= solver.projection_radius
    z1 = jnp.where(local, jnp.clip(s.z + d, lower, upper), s.z + d)
    f1, phi1, psi1 = _evaluate(fn, z1, theta, lower, upper)

    def ls_cond(c):
        t, _, _, psi_t, k = c
        return live & ~armijo_ok(t, psi_t) & (k < solver.max_backtracks)

    def ls_body(c):
        t, _, _, _, k = c
        t = t * solver.shrink
        f_t, phi_t, psi_t = _evaluate(fn, s.z + t * d, theta, lower, upper)
        return t, f_t, phi_t, psi_t, k + 1

    t, f_t, phi_t, psi_t, _ = lax.while_loop(
        ls_cond, ls_body, (t1, f1, phi1, psi1, jnp.array(0, dtype=jnp.int32))
    )
    # A zero merit gradient at a non-solution is a stationary point of the merit: the
    # step is zero and "accepted", so stop here instead of spinning to the limit.
    stationary = jnp.linalg.norm(grad) <= jnp.finfo(s.z.dtype).eps * (1.0 + s.psi)
    accepted = armijo_ok(t, psi_t) & jnp.isfinite(psi_t) & ~stationary
    z_new = jnp.where(t == 1, z1, s.z + t * d)
    finite = jnp.all(jnp.isfinite(z_new)) & jnp.all(jnp.isfinite(grad))
    z_new = jnp.where(accepted, z_new, s.z)
    f_new = jnp.where(accepted, f_t, s.f)
    phi_new = jnp.where(accepted, phi_t, s.phi)
    psi_new = jnp.where(accepted, psi_t, s.psi)
    res = natural_residual(z_new, f_new, lower, upper)
    converged = res <= tol
    result = RESULTS.where(
        converged,
        RESULTS.successful,
        RESULTS.where(
            ~finite,
            RESULTS.nonfinite,
            RESULTS.where(accepted, RESULTS.max_iterations_reached, RESULTS.line_search_failed),
        ),
    )
    return _State(
        z=z_new,
        f=f_new,
        phi=phi_new,
        psi=psi_new,
        history=jnp.roll(s.history, 1).at[0].set(psi_new),
        residual=res,
        iterations=s.iterations + 1,
        result=result,
        done=converged | ~accepted | ~finite,
        step_size=jnp.where(accepted, t, 0.0),
    )


def finalize(fn, theta, lower, upper, solver: SemismoothNewton, s: _State) -> MCPSolution:
    """Return a point inside the box, with components at their bounds snapped exactly.

    Fischer-Burmeister iterates approach active bounds to within the tolerance, from
    either side. The returned point is `clip(z)` with every component whose natural-map
    step `z - F` leaves the box set exactly to that bound (a saturated control equals its
    limit); its residual is re-evaluated. It replaces the iterate when it is within the
    tolerance or no worse, which is always in practice; otherwise (never seen) the iterate
    itself is returned so that `converged` keeps implying `residual <= atol`.
    """
    tol = solver.tolerance(s.z.dtype)
    step = s.z - s.f
    z_snap = jnp.where(step <= lower, lower, jnp.where(step >= upper, upper, s.z))
    z_snap = jnp.clip(z_snap, lower, upper)
    # Re-evaluate only if something moved (a real branch for single solves).
    res_snap = lax.cond(
        jnp.any(z_snap != s.z),
        lambda: natural_residual(z_snap, fn(z_snap, theta), lower, upper),
        lambda: s.residual,
    )
    use = (res_snap <= jnp.maximum(s.residual, tol)) & jnp.all(jnp.isfinite(z_snap))
    z = jnp.where(use, z_snap, s.z)
    residual = jnp.where(use, res_snap, s.residual)
    return MCPSolution(z=z, result=s.result, residual=residual, iterations=s.iterations)


def iterate(
    fn,
    theta,
    lower: jax.Array,
    upper: jax.Array,
    z0: jax.Array,
    valid: jax.Array,
    solver: SemismoothNewton,
    structure: AbstractStructure,
) -> MCPSolution:
    """Run the Newton iteration from `z0`; `valid` is False for rejected input."""
    state = init_state(fn, theta, lower, upper, z0, valid, solver)

    def cond(c):
        s = c[0]
        return ~s.done & (s.iterations < solver.max_iterations)

    if solver.jacobian_reuse == 1:

        def body(c):
            return (step(fn, theta, lower, upper, solver, structure, c[0]),)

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
            return step(fn, theta, lower, upper, solver, structure, s, jac=jac), jac, age

        state, _, _ = lax.while_loop(
            cond, body, (state, jac0, jnp.array(solver.jacobian_reuse, jnp.int32))
        )
    return finalize(fn, theta, lower, upper, solver, state)


def _take(tree, idx):
    return jax.tree_util.tree_map(lambda a: a[idx], tree)


def _select(pred, new, old):
    def sel(a, b):
        p = pred.reshape(pred.shape + (1,) * (a.ndim - pred.ndim))
        return jnp.where(p, a, b)

    return jax.tree_util.tree_map(sel, new, old)


def iterate_queue(
    fn,
    thetas,
    lower: jax.Array,
    upper: jax.Array,
    z0s: jax.Array,
    valids: jax.Array,
    solver: SemismoothNewton,
    structure: AbstractStructure,
    slots: int,
    tail_slots: int | None = None,
) -> MCPSolution:
    """Solve `B` problems (leading axis of `thetas`, `z0s`) with `slots` Newton iterations
    in flight: whenever a slot's problem finishes, its result is written out and the slot
    takes the next unsolved problem. The cost follows the *mean* iteration count of the
    batch, where a plain `vmap` pays for the slowest member on every member.

    Once every problem has been handed out and at most `tail_slots` are still running,
    those are moved to a narrower loop of `tail_slots` slots (default `slots // 8`; `0`
    or anything `>= slots` disables it): a pass costs in proportion to its width, and
    the last few slow members (a hopeless warm start that runs to the iteration limit,
    say) would otherwise keep every idle slot of the wide loop computing. Measured on
    receding-horizon steps of 100 intersection episodes: 2.2x fewer seconds per step.
    """
    n_problems = z0s.shape[0]
    slots = min(slots, n_problems)
    tail_slots = slots // 8 if tail_slots is None else int(tail_slots)
    dtype = z0s.dtype
    v_init = jax.vmap(init_state, in_axes=(None, 0, None, None, 0, 0, None))
    v_step = jax.vmap(step, in_axes=(None, 0, None, None, None, None, 0, 0))
    v_final = jax.vmap(finalize, in_axes=(None, 0, None, None, None, 0))

    first = jnp.arange(slots)
    state = v_init(fn, _take(thetas, first), lower, upper, z0s[first], valids[first], solver)
    code = RESULTS.max_iterations_reached._value
    unsolved = jax.tree_util.tree_unflatten(
        jax.tree_util.tree_structure(RESULTS.successful),
        [jnp.full((n_problems,), code, dtype=jnp.asarray(code).dtype)],
    )
    empty = MCPSolution(
        z=jnp.zeros_like(z0s),
        result=unsolved,
        residual=jnp.full((n_problems,), jnp.inf, dtype),
        iterations=jnp.zeros((n_problems,), jnp.int32),
    )
    carry = (first.astype(jnp.int32), state, jnp.array(slots, jnp.int32), empty)

    def body(c):
        idx, st, nxt, out = c
        active = idx < n_problems
        finished = active & (st.done | (st.iterations >= solver.max_iterations))

        def retire_and_refill(args):
            idx, st, nxt, out = args
            safe = jnp.minimum(idx, n_problems - 1)
            sol = v_final(fn, _take(thetas, safe), lower, upper, solver, st)
            target = jnp.where(finished, idx, n_problems)  # out of range: dropped
            out = jax.tree_util.tree_map(lambda o, v: o.at[target].set(v, mode="drop"), out, sol)
            rank = jnp.cumsum(finished) - 1
            new_idx = jnp.where(finished, nxt + rank, idx)
            new_idx = jnp.where(finished & (new_idx >= n_problems), n_problems, new_idx)
            take = jnp.minimum(new_idx, n_problems - 1)
            refill = finished & (new_idx < n_problems)

            def fill(st):
                t = take
                fresh = v_init(fn, _take(thetas, t), lower, upper, z0s[t], valids[t], solver)
                return _select(refill, fresh, st)

            # Once every problem is handed out there is nothing to refill: skip the
            # initial evaluations of all slots.
            st = lax.cond(jnp.any(refill), fill, lambda st: st, st)
            return new_idx.astype(jnp.int32), st, nxt + jnp.sum(finished).astype(jnp.int32), out

        idx, st, nxt, out = lax.cond(
            jnp.any(finished), retire_and_refill, lambda a: a, (idx, st, nxt, out)
        )
        active = idx < n_problems
        run = active & ~st.done
        safe = jnp.minimum(idx, n_problems - 1)

        def advance(st):
            stepped = v_step(fn, _take(thetas, safe), lower, upper, solver, structure, st, run)
            return _select(run, stepped, st)

        # Skipped when every slot holds a finished problem (e.g. warm starts that were
        # already solutions): they are retired at the next pass without a wasted step.
        st = lax.cond(jnp.any(run), advance, lambda st: st, st)
        return idx, st, nxt, out

    def busy(c):
        return jnp.any(c[0] < n_problems)

    if not 0 < tail_slots < slots:
        _, _, _, out = lax.while_loop(busy, body, carry)
        return out

    def wide(c):
        # Keep the wide loop while problems wait or more than `tail_slots` still run.
        n_running = jnp.sum(c[0] < n_problems)
        return busy(c) & ((c[2] < n_problems) | (n_running > tail_slots))

    idx, st, nxt, out = lax.while_loop(wide, body, carry)
    # Move the (at most tail_slots) running problems to the front and keep only those.
    order = jnp.argsort(idx >= n_problems, stable=True)[:tail_slots]
    carry = (idx[order], _take(st, order), nxt, out)
    _, _, _, out = lax.while_loop(busy, body, carry)
    return out
