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
When the iteration stalls, a member switches strategy in its own slot (smoothing
continuation, proximal perturbation, restarts: `fallback_update`); the batch never goes
sequential. Why this method: it is warm-startable (a previous solution is accepted after
one residual evaluation, unlike interior points that must re-centre), handles `+-inf` bounds
componentwise, and converges locally superlinearly at nondegenerate solutions.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jax import lax

from ._fallback import fallback_update
from ._fischer_burmeister import natural_residual
from ._solution import RESULTS, MCPSolution
from ._state import State as _State
from ._state import evaluate as _evaluate
from ._state import fb as _fb
from ._state import perturbation as _perturbation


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
        stall_patience, stall_decrease: the iteration counts as stalled when the line
            search fails or `|Phi|_inf` has not fallen below `stall_decrease` times its
            best value for `stall_patience` iterations; then the member switches strategy
            in its own slot (`fallback_update`).
        fallback: what a stalled member does: `"restart"` (default: restart from
            `restart_point`), `"smoothing"` (first a continuation on the smoothed
            Fischer-Burmeister system, the central path of interior-point methods, from
            where it stands; restarts when that is exhausted) or `"proximal"` (first
            Billups' proximal perturbation `F + eps (z - z_k)`). The continuations keep
            close to the current point, which is what a warm-started receding-horizon
            solve needs (`inverse_games.simulation.STEP_SOLVER` uses `"smoothing"`);
            restarts are what cold solves of hard games need.
        fallback_init, fallback_decrease, fallback_increase, fallback_accuracy,
            fallback_min, fallback_max: the perturbation level's first value, its factor
            after a solved subproblem and after a stalled one, the relative accuracy that
            counts as solved, the level below which the plain problem is resumed, and the
            level beyond which the member restarts.
        max_restarts: restarts from `restart_point` once the perturbations are exhausted
            (then `RESULTS.line_search_failed`).
        fallback_patience: `stall_patience` of the perturbed subproblems (None: the same).
        restart_spread: restart points of two-sided components are drawn uniformly in the
            central `restart_spread` fraction of their box (`restart_point`).
        fallback_stalls: stalled subproblems after which the continuation counts as
            exhausted (else the level can cycle: solved at a small level, stalled at it,
            raised, solved again, ...).

    Defaults chosen by measurement (2-core CPU, float64) on intersection games drawn
    wide (bench/_wide.py, cold starts, KKT structure; 400 instances while tuning, then a
    fresh set of 1000) and the 27 MCPLIB (problem, start) pairs (dense structure): plain
    Newton (no stall test, 100 iterations) 94.3% / 21 of 27; smoothing then restarts,
    patience 20, 200 iterations 98.5% / 22; the proximal perturbation instead 97.3% / 22;
    restarts alone 97.8% / 21; with the Levenberg-Marquardt cap of `DenseStructure` and
    restart points for one-sided components - / 26; subproblem patience 8 and restarts in
    the central quarter of the box 99.75% of the 400 but 98.4% of the 1000 (the budget
    ran out: hard games need 200-400 iterations); with 400 iterations and 8 restarts,
    smoothing first 99.5% of the 1000, restarts alone 99.8% (and faster, 10.5 against
    14.2 s) / 26 of 27. A fast-path patience of 10 stops slow but healthy global phases
    of cold solves (74.5% of the wide games solved with restarts disabled); warm-started
    receding-horizon steps, whose stalls are real, do best with 8 and the smoothing
    continuation (restarts alone there: 259 failed steps against 8 in 100 episodes).
    """

    atol: float | None = eqx.field(default=None, static=True)
    max_iterations: int = eqx.field(default=400, static=True)
    max_backtracks: int = eqx.field(default=30, static=True)
    memory: int = eqx.field(default=3, static=True)
    projection_radius: float = eqx.field(default=1e-2, static=True)
    jacobian_reuse: int = eqx.field(default=2, static=True)
    armijo: float = eqx.field(default=1e-4, static=True)
    shrink: float = eqx.field(default=0.5, static=True)
    descent_rho: float = eqx.field(default=1e-10, static=True)
    descent_power: float = eqx.field(default=2.1, static=True)
    fallback: str = eqx.field(default="restart", static=True)
    stall_patience: int = eqx.field(default=20, static=True)
    stall_decrease: float = eqx.field(default=0.5, static=True)
    fallback_init: float = eqx.field(default=1e-2, static=True)
    fallback_decrease: float = eqx.field(default=0.1, static=True)
    fallback_increase: float = eqx.field(default=10.0, static=True)
    fallback_accuracy: float = eqx.field(default=0.1, static=True)
    fallback_min: float = eqx.field(default=1e-4, static=True)
    fallback_max: float = eqx.field(default=1e4, static=True)
    max_restarts: int = eqx.field(default=8, static=True)
    restart_spread: float = eqx.field(default=0.25, static=True)
    fallback_stalls: int = eqx.field(default=3, static=True)
    fallback_patience: int | None = eqx.field(default=8, static=True)

    def __check_init__(self):
        # (holds, message) in the order they are reported: the first that fails raises.
        checks = (
            (self.atol is None or self.atol > 0, f"atol must be positive, got {self.atol}"),
            (self.max_iterations >= 0,
             f"max_iterations must be >= 0, got {self.max_iterations}"),
            (0 < self.shrink < 1, f"shrink must lie in (0, 1), got {self.shrink}"),
            (0 < self.armijo < 0.5, f"armijo must lie in (0, 0.5), got {self.armijo}"),
            (self.memory >= 1, f"memory must be >= 1, got {self.memory}"),
            (self.jacobian_reuse >= 1,
             f"jacobian_reuse must be >= 1, got {self.jacobian_reuse}"),
            (self.max_backtracks >= 0,
             f"max_backtracks must be >= 0, got {self.max_backtracks}"),
            (self.projection_radius >= 0,
             f"projection_radius must be >= 0, got {self.projection_radius}"),
            (self.descent_rho >= 0 and self.descent_power > 0,
             "descent_rho must be >= 0 and descent_power > 0"),
            (self.fallback_patience is None or self.fallback_patience >= 1,
             f"fallback_patience must be >= 1, got {self.fallback_patience}"),
            (self.fallback_stalls >= 1,
             f"fallback_stalls must be >= 1, got {self.fallback_stalls}"),
            (0 <= self.restart_spread <= 1,
             f"restart_spread must lie in [0, 1], got {self.restart_spread}"),
            (self.max_restarts >= 0, f"max_restarts must be >= 0, got {self.max_restarts}"),
            (self.stall_patience >= 1,
             f"stall_patience must be >= 1, got {self.stall_patience}"),
            (0 < self.stall_decrease <= 1,
             f"stall_decrease must lie in (0, 1], got {self.stall_decrease}"),
            (self.fallback in ("restart", "smoothing", "proximal"),
             f"fallback must be 'restart', 'smoothing' or 'proximal', got {self.fallback!r}"),
            (0 < self.fallback_min <= self.fallback_init <= self.fallback_max,
             "need 0 < fallback_min <= fallback_init <= fallback_max, got "
             f"{self.fallback_min}, {self.fallback_init}, {self.fallback_max}"),
            (0 < self.fallback_decrease < 1 and self.fallback_increase > 1,
             "need 0 < fallback_decrease < 1 < fallback_increase"),
            (0 < self.fallback_accuracy < 1,
             f"fallback_accuracy must lie in (0, 1), got {self.fallback_accuracy}"),
        )  # fmt: skip
        for holds, message in checks:
            if not holds:
                raise ValueError(message)

    def tolerance(self, dtype) -> float:
        if self.atol is not None:
            return float(self.atol)
        dtype = np.dtype(dtype)
        if dtype == np.float64:
            return 1e-8
        if dtype == np.float32:
            return 1e-5
        return float(np.sqrt(np.finfo(dtype).eps))  # half precision: what it can reach


def init_state(fn, theta, lower, upper, z0, valid, solver: SemismoothNewton) -> _State:
    """Evaluate the initial guess; a valid, already-solved or rejected start is `done`."""
    tol = solver.tolerance(z0.dtype)
    zero = jnp.zeros((), dtype=z0.dtype)
    f0, phi0, psi0 = _evaluate(fn, z0, theta, lower, upper, solver, zero, z0)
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
    residual0 = jnp.where(finite0, res0, jnp.inf)
    return _State(
        z=z0,
        f=f0,
        phi=phi0,
        psi=psi0,
        history=jnp.full((solver.memory,), psi0),
        residual=residual0,
        iterations=jnp.array(0, dtype=jnp.int32),
        result=result0,
        done=~valid | ~finite0 | (res0 <= tol),
        step_size=zero,
        level=zero,
        center=z0,
        sub_reference=jnp.max(jnp.abs(phi0), initial=0.0),
        best=jnp.max(jnp.abs(phi0), initial=0.0),
        since_best=jnp.array(0, dtype=jnp.int32),
        origin=z0,
        restarts=jnp.array(0, dtype=jnp.int32),
        pending=jnp.zeros((), bool),
        detoured=jnp.zeros((), bool),
        sub_stalls=jnp.array(0, dtype=jnp.int32),
    )


def step(
    fn,
    theta,
    lower,
    upper,
    solver: SemismoothNewton,
    structure,
    s: _State,
    live=None,
    jac=None,
    accept=None,
) -> _State:
    """One globalised semismooth Newton iteration on the current (perturbed) problem,
    followed by the proximal-perturbation bookkeeping (`proximal_update`).

    `live` (default `~s.done`) marks members whose result is used: under `vmap` the line
    search of dead members (finished, or stale queue slots) must not keep the batched
    backtracking loop running.
    """
    live = ~s.done if live is None else live
    tol = solver.tolerance(s.z.dtype)
    jac = structure.linearise(fn, s.z, theta) if jac is None else jac
    level, center = s.level, s.center
    eps, _ = _perturbation(solver, level)
    _, alpha, beta = _fb(solver, s.z, s.f, lower, upper, level, center)
    # d(F + eps (z - c))/dz = J + eps I, so the proximal term only adds eps * beta to the
    # diagonal weight (and smoothing changes alpha and beta): every structure solves the
    # perturbed system unchanged.
    d, grad = structure.newton_direction(jac, alpha + eps * beta, beta, s.phi)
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
    local = (s.residual <= solver.projection_radius) & (level == 0)
    z1 = jnp.where(local, jnp.clip(s.z + d, lower, upper), s.z + d)
    f1, phi1, psi1 = _evaluate(fn, z1, theta, lower, upper, solver, level, center)

    def ls_cond(c):
        t, _, _, psi_t, k = c
        return live & ~armijo_ok(t, psi_t) & (k < solver.max_backtracks)

    def ls_body(c):
        t, _, _, _, k = c
        t = t * solver.shrink
        f_t, phi_t, psi_t = _evaluate(fn, s.z + t * d, theta, lower, upper, solver, level, center)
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
    # Equilibrium selection: a solution reached after a fallback (a continuation or a
    # restart, which may drift or jump to another equilibrium) counts only if the
    # caller's `accept(z, theta)` holds (say, no predicted collision); otherwise the
    # member restarts. Solutions on the plain Newton path from the initial guess always
    # count (continuity with the warm start).
    if accept is None:
        admissible = jnp.ones((), bool)
    else:
        admissible = ~s.detoured | jnp.asarray(accept(z_new, theta), bool)
    converged = (res <= tol) & admissible
    rejected = (res <= tol) & ~admissible
    moved = _State(
        z=z_new,
        f=f_new,
        phi=phi_new,
        psi=psi_new,
        history=jnp.roll(s.history, 1).at[0].set(psi_new),
        residual=res,
        iterations=s.iterations + 1,
        result=s.result,
        done=s.done,
        step_size=jnp.where(accepted, t, 0.0),
        level=level,
        center=center,
        sub_reference=s.sub_reference,
        best=s.best,
        since_best=s.since_best,
        origin=s.origin,
        restarts=s.restarts,
        pending=s.pending,
        detoured=s.detoured,
        sub_stalls=s.sub_stalls,
    )
    moved, gave_up = fallback_update(lower, upper, solver, moved, accepted, converged, rejected)
    result = RESULTS.where(
        converged,
        RESULTS.successful,
        RESULTS.where(
            ~finite,
            RESULTS.nonfinite,
            RESULTS.where(gave_up, RESULTS.line_search_failed, RESULTS.max_iterations_reached),
        ),
    )
    return eqx.tree_at(
        lambda st: (st.result, st.done), moved, (result, converged | gave_up | ~finite)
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
