"""Decentralised receding-horizon simulation of many episodes in lockstep.

At every step each agent solves the game it believes in and applies the first control of
its plan; the true state advances with the true dynamics (the game's). The opponent (and,
without a planner, the ego too) plays the game with the true parameters: then both agents
solve the *same* game from the same state and warm start, so one solve serves both.
Episodes advance together, and each step is one batched, warm-started solve of all
episodes through the work-queue solver (`solve_games`), so a dataset costs about
`steps x (batched solve)` rather than `episodes x steps x (one solve)`.

A solve that stalls switches strategy inside the batched step, in its own slot (the
smoothing continuation, then restarts, of `SemismoothNewton`). Equilibrium selection: the
equilibrium tracked from the warm start is kept whenever the solve converges on its path;
one found only after a restart is adopted only if `scenario.admissible` accepts it (for
the intersection: no predicted collision); otherwise the next restart is tried. A step
that still fails is handled as a driver would: the agent keeps executing its last
successful plan (shifted one step per failure) and, once that is used up, brakes
(`scenario.brake`). Every such step is counted in `EpisodeBatch.failures`. An optional
sequential Levenberg-Marquardt retry (`rescue=True`, off by default) is counted in
`EpisodeBatch.rescued`.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int, PRNGKeyArray, PyTree

from ..games import shift_warm_start, solve_games
from ..scenarios import AbstractScenario
from ..solver import DenseStructure, SemismoothNewton
from ._planner import STEP_SOLVER, AbstractPlanner, Belief, History
from ._tracking import PIDTracking


class EpisodeBatch(eqx.Module):
    """Simulated episodes (leading axis: episode).

    Attributes:
        states: `(E, S + 1, nx)` true joint states, row 0 the initial state.
        controls: `(E, S, nu)` applied joint controls.
        params: the true game parameters, batched `(E, ...)`.
        failures: `(E, S)` steps where the opponent's (or shared) solve failed and the
            fallback was applied.
        ego_failures: `(E, S)` the same for the ego's planner (all False without one).
        rescued: `(E, S)` steps whose first solve failed and the robust retry succeeded.
        iterations: `(E, S)` Newton iterations of the opponent's (or shared) solve.
        plans: `(E, S, T + 1, nx)` the joint trajectory the opponent's game predicted at
            each step (for animations), or `None` when not recorded.
        beliefs: with a planner, what it believed at every step (`Belief` with
            `(E, S, K, d)` hypotheses); `None` without one.
        ego_fallback: `(E, S)` what the ego executed: 0 the new plan, 1 the previous
            plan (its solve failed), 2 braking (no plan left); all 0 without a planner.
        ego_iterations: `(E, S)` Newton iterations of the planner's solves (0 without).
        ego_plans: `(E, S, T, nu_0)` the ego's planned controls at each step, recorded
            with the plans (`record_plans`) and a planner.
        tracking_error: with `tracking`, `(E, S)` the largest distance of a vehicle's
            position after the step from where its control would have put it (scenario
            length units); `None` without.
    """

    states: Float[Array, "E S1 nx"]
    controls: Float[Array, "E S nu"]
    params: PyTree
    failures: Bool[Array, "E S"]
    ego_failures: Bool[Array, "E S"]
    rescued: Bool[Array, "E S"]
    iterations: Int[Array, "E S"]
    plans: Float[Array, "E S T1 nx"] | None
    beliefs: Belief | None = None
    ego_fallback: Int[Array, "E S"] | None = None
    ego_iterations: Int[Array, "E S"] | None = None
    ego_plans: Float[Array, "E S T nu"] | None = None
    tracking_error: Float[Array, "E S"] | None = None

    @property
    def n_episodes(self) -> int:
        return self.states.shape[0]

    @property
    def n_steps(self) -> int:
        return self.controls.shape[1]


class _Shift(eqx.Module):
    """Batched receding-horizon shift of flat warm starts (a module, so that compiled
    steps are reused across `simulate` calls)."""

    horizon: int = eqx.field(static=True)
    control_dims: tuple[int, ...] = eqx.field(static=True)
    layout: tuple[tuple[int, int], ...] = eqx.field(static=True)

    def __call__(self, z):
        return jax.vmap(
            lambda v: shift_warm_start(v, self.horizon, self.control_dims, self.layout)
        )(z)


class _Fallback(eqx.Module):
    """Last successful plan of every episode: its joint controls `(E, T, nu)`, the steps
    since (`age`), and the warm start for the next solve."""

    controls: Array
    age: Array
    warm: Array


def _joint_controls(solution) -> Array:
    """`(E, T, nu)` joint controls of a batched solution."""
    return jnp.concatenate(solution.controls, axis=-1)


def _joint_states(solution) -> Array:
    return jnp.concatenate(solution.states, axis=-1)


def simulate(
    scenario: AbstractScenario,
    initial_states: Float[Array, "E nx"],
    params: PyTree,
    *,
    steps: int | None = None,
    planner: AbstractPlanner | None = None,
    record_plans: bool = False,
    slots: int | None = None,
    key: PRNGKeyArray | None = None,
    planner_keys: PRNGKeyArray | None = None,
    progress: Callable[[int, int], None] | None = None,
    rescue: bool = False,
    solver: SemismoothNewton | None = None,
    devices: Sequence[jax.Device] | None = None,
    tracking: PIDTracking | None = None,
) -> EpisodeBatch:
    """Simulate `E` episodes of `scenario` in lockstep.

    Args:
        scenario: the scenario (its game, dynamics and fallback braking).
        initial_states: `(E, nx)` joint initial states.
        params: true game parameters batched over episodes (every leaf `(E, ...)`).
        steps: number of simulation steps (default `scenario.episode_steps`).
        planner: the ego's planner; `None` means the ego plays the true game too.
        record_plans: keep every step's predicted trajectories (memory `E*S*(T+1)*nx`).
        slots: work-queue width of the batched solves (see `solve_games`).
        key: PRNG key for stochastic planners (each step's `plan` gets one derived key).
        planner_keys: `(E, ...)` one key per episode for the planner's `init` (default
            split from `key`); give them to make an episode's draws independent of the
            batch it is simulated in (the study uses `fold_in(seed + 1, trial)`).
        progress: called as `progress(step, steps)` after every step.
        rescue: retry failed solves with Levenberg-Marquardt steps from the warm start
            (a retry from scratch is not tried: it can jump to another equilibrium, seen
            to put the cars on a collision course). Off by default: it rescued about one
            failure in ten at several times the cost of a solve.
        solver: options of every step's solve, the first (cold) one included (default
            `STEP_SOLVER`: at most 80 iterations, a stall declared after 8 iterations
            without halving the residual, then the smoothing continuation and restarts
            of `SemismoothNewton`, in the member's own slot of the batched step).
            Measured on 100 dataset episodes (7,600 steps, 2-core CPU): the former
            plain Newton with a 40-iteration cap failed 136 steps in 23 episodes in
            34.5 s; patience 20 (the cold-solve default) 175; patience 10, 40
            iterations 50; patience 8, 60 iterations 13; patience 8, 80 iterations 8
            steps in 7 episodes in 28.8 s (a stall is caught early, so failing steps
            cost fewer iterations). Restarted solves are adopted only if
            `scenario.admissible` holds (equilibrium selection: the tracked equilibrium
            first, never a restart's predicted collision).
        devices: every step's batch of solves is split over these devices
            (`solve_games`; default one device). The planner's own solves are its own.
        tracking: the vehicles' low-level control (`PIDTracking`): every player's
            control is tracked by PID controllers on a lagging, saturating bicycle
            instead of applied as it is, so the observed states carry tracking error
            (`EpisodeBatch.tracking_error`). `None` (default) applies the controls.

    Returns:
        `EpisodeBatch`.
    """
    steps = scenario.episode_steps if steps is None else int(steps)
    x = _checked_states(scenario, initial_states, steps)
    game, n_ep = scenario.game(), x.shape[0]
    key = jax.random.PRNGKey(0) if key is None else key
    solve = functools.partial(
        solve_games, game, slots=slots, solver=STEP_SOLVER if solver is None else solver,
        accept=scenario.admissible, devices=devices,
    )  # fmt: skip
    # The first (cold) solve uses the same options as the warm ones: one compilation
    # instead of two (compiling dominated short runs), and episode starts are easy
    # (median 10 iterations, well inside the warm cap).
    n_z = game.mcp_size(x.dtype, jax.tree_util.tree_map(lambda a: a[0], params))
    sol = solve(x, params, warm_starts=jnp.zeros((n_ep, n_z), x.dtype))
    shift = _Shift(game.horizon, game.control_dims, sol.layout)
    fallback = _Fallback(
        controls=jnp.zeros((n_ep, game.horizon, sum(game.control_dims)), x.dtype),
        age=jnp.full((n_ep,), game.horizon, jnp.int32),  # no plan yet: brake
        warm=jnp.zeros_like(sol.mcp.z),
    )
    history = jnp.zeros((n_ep, steps + 1, game.state_dim), x.dtype).at[:, 0].set(x)
    ego = None
    if planner is not None:
        key, sub = jax.random.split(key)
        carry = _planner_init(planner, scenario, x, params, sub, planner_keys)
        ego = _Ego(planner, carry, fallback, game.control_dims)
    memory = None if tracking is None else tracking.init(game, n_ep, x.dtype)
    record = _Record(x, record_plans)
    for t in range(steps):
        if t > 0:
            sol = solve(x, params, warm_starts=fallback.warm)
        saved = jnp.zeros((n_ep,), bool)
        if rescue and t > 0:
            sol, saved = _rescue(game, sol, x, params, fallback.warm)
        u, fallback, failed = _advance(scenario, sol, fallback, x, shift)
        if ego is not None:
            key, sub = jax.random.split(key)
            u = ego.step(scenario, History(states=history, t=jnp.asarray(t, jnp.int32)), x,
                         u, sub, record)  # fmt: skip
        else:
            record.ego_fails.append(jnp.zeros((n_ep,), bool))
        gap = None
        if tracking is None:
            x = _step(game, x, u)
        else:
            x, memory, gap = tracking.step(game, x, u, memory)
        history = history.at[:, t + 1].set(x)
        record.step(x, u, failed, sol, saved, gap)
        if progress is not None:
            progress(t + 1, steps)
    return record.batch(params)


def _checked_states(scenario, initial_states, steps: int):
    if steps < 1:
        raise ValueError(f"simulate: steps must be >= 1, got {steps}")
    x = jnp.asarray(initial_states)
    state_dim = scenario.game().state_dim
    if x.ndim != 2 or x.shape[1] != state_dim:
        raise ValueError(f"simulate: initial_states has shape {x.shape}, expected (E, {state_dim})")
    return x


def _planner_init(planner, scenario, x, params, key, planner_keys):
    n_ep = x.shape[0]
    if planner_keys is None:
        planner_keys = jax.random.split(key, n_ep)
    elif jnp.shape(planner_keys)[:1] != (n_ep,):
        raise ValueError(
            f"simulate: planner_keys has shape {jnp.shape(planner_keys)}, expected one "
            f"key per episode ({n_ep}, ...)"
        )
    return planner.init(scenario, x, params, key=planner_keys)


class _Ego:
    """The ego's planner between steps: its carry and its own fallback plan."""

    def __init__(self, planner, carry, fallback, control_dims: tuple[int, ...]):
        self.planner, self.carry, self.fallback = planner, carry, fallback
        # The joint control's width and the ego's share of it, once (not per step).
        self.nu, self.nu0 = sum(control_dims), control_dims[0]

    def step(self, scenario, hist, x, u, key, record):
        """The joint controls with the ego's replaced by its plan's (recorded)."""
        plan, self.carry = self.planner.plan(self.carry, hist, key=key)
        ego_u, self.fallback, code = _ego_step(plan, self.fallback, x, scenario, self.nu)
        record.ego_fails.append(~plan.ok)
        record.beliefs.append(plan.belief)
        record.ego_codes.append(code)
        record.ego_iters.append(plan.iterations)
        if record.plans_on:
            record.ego_plans.append(plan.controls)
        return jnp.concatenate([ego_u, u[:, self.nu0 :]], axis=1)


class _Record:
    """Every step's states, controls, solver reports and the ego's, stacked at the end."""

    def __init__(self, x, plans_on: bool):
        self.plans_on = plans_on
        self.states, self.controls, self.fails, self.iters, self.rescued = [x], [], [], [], []
        self.plans, self.tracking = [], []
        self.ego_fails, self.beliefs, self.ego_codes, self.ego_iters, self.ego_plans = (
            [], [], [], [], [],
        )  # fmt: skip

    def step(self, x, u, failed, sol, saved, gap) -> None:
        self.states.append(x)
        self.controls.append(u)
        self.fails.append(failed)
        self.iters.append(sol.iterations)
        self.rescued.append(saved)
        if gap is not None:
            self.tracking.append(gap)
        if self.plans_on:
            self.plans.append(_joint_states(sol))

    def batch(self, params) -> EpisodeBatch:
        return EpisodeBatch(
            states=jnp.stack(self.states, axis=1),
            controls=jnp.stack(self.controls, axis=1),
            params=params,
            failures=jnp.stack(self.fails, axis=1),
            ego_failures=jnp.stack(self.ego_fails, axis=1),
            rescued=jnp.stack(self.rescued, axis=1),
            iterations=jnp.stack(self.iters, axis=1),
            plans=jnp.stack(self.plans, axis=1) if self.plans_on else None,
            beliefs=_stack(self.beliefs),
            ego_fallback=_stack(self.ego_codes),
            ego_iterations=_stack(self.ego_iters),
            ego_plans=_stack(self.ego_plans),
            tracking_error=jnp.stack(self.tracking, axis=1) if self.tracking else None,
        )


def _stack(items):
    """Stack per-step pytrees along a new step axis 1 (`None` for no items)."""
    if not items:
        return None
    return jax.tree_util.tree_map(lambda *a: jnp.stack(a, axis=1), *items)


RESCUE_BATCH = 8  # failed members are retried this many at a time (one compilation)


def _rescue(game, sol, x, params, warm):
    """Retry failed members from their warm start with `DenseStructure`
    (Levenberg-Marquardt) steps; keep the retries that converge."""
    saved = np.zeros(x.shape[0], bool)
    failed = np.nonzero(~np.asarray(sol.converged))[0]
    for start in range(0, len(failed), RESCUE_BATCH):
        idx = failed[start : start + RESCUE_BATCH]
        pad = np.concatenate([idx, np.full(RESCUE_BATCH - len(idx), idx[-1])])
        sub_p = jax.tree_util.tree_map(lambda a, pad=pad: a[pad], params)
        retry = solve_games(
            game,
            x[pad],
            sub_p,
            warm_starts=warm[pad],
            structure=DenseStructure(),
            slots=RESCUE_BATCH,
        )
        ok = np.asarray(retry.converged)[: len(idx)]
        take = idx[ok]
        if take.size:
            src = np.nonzero(ok)[0]
            sol = jax.tree_util.tree_map(
                lambda full, part, take=take, src=src: full.at[take].set(part[src]), sol, retry
            )
            saved[take] = True
    return sol, jnp.asarray(saved)


def _apply(ok, plan_u, fallback: _Fallback, x, scenario, warm_new, shift):
    """Controls to apply given a new plan (`ok`) or the fallback, and the new fallback."""
    horizon = plan_u.shape[1]
    age = jnp.where(ok, 0, fallback.age + 1)
    controls = jnp.where(ok[:, None, None], plan_u, fallback.controls)
    idx = jnp.minimum(age, horizon - 1)
    planned = jnp.take_along_axis(controls, idx[:, None, None], axis=1)[:, 0]
    brake = jax.vmap(scenario.brake)(x)
    u = jnp.where((age < horizon)[:, None], planned, brake)
    warm = jnp.where(ok[:, None], warm_new, shift(fallback.warm))
    return u, _Fallback(controls=controls, age=age, warm=warm)


@eqx.filter_jit
def _advance(scenario, sol, fallback, x, shift):
    ok = sol.converged
    warm = shift(sol.mcp.z)
    u, fallback = _apply(ok, _joint_controls(sol), fallback, x, scenario, warm, shift)
    return u, fallback, ~ok


@eqx.filter_jit
def _ego_step(plan, fallback, x, scenario, nu):
    """The ego's controls from its plan, or (where the plan failed) from its previous
    plan or braking; `code` says which (0, 1, 2)."""
    ego = plan.controls
    nu0 = ego.shape[-1]
    plan_u = jnp.zeros(ego.shape[:2] + (nu,), ego.dtype).at[:, :, :nu0].set(ego)
    u, fallback = _apply(plan.ok, plan_u, fallback, x, scenario, fallback.warm, lambda w: w)
    horizon = ego.shape[1]
    code = jnp.where(plan.ok, 0, jnp.where(fallback.age < horizon, 1, 2)).astype(jnp.int8)
    return u[:, :nu0], fallback, code


@eqx.filter_jit
def _step(game, x, u):
    return jax.vmap(game.step)(x, u)
