"""The planner interface: how the ego chooses its controls from what it has observed.

Planners act on a *batch* of episodes at once (unlike most modules here, which act on one
example and are vmapped by their callers). Why: a planner's cost is its game solves, and
the work-queue solver (`solve_games`) lets a converged episode hand its slot to the next,
while `jax.vmap` of a solve runs every episode as long as the slowest one (about 8 times
fewer games per second on the intersection).
"""

from __future__ import annotations

import abc
import functools

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int, PRNGKeyArray, PyTree

from ..games import solve_games
from ..scenarios import AbstractScenario
from ..solver import SemismoothNewton

STEP_SOLVER = SemismoothNewton(
    max_iterations=80, stall_patience=8, fallback="smoothing", max_restarts=3
)


class History(eqx.Module):
    """What the ego has observed so far, for a batch of `E` episodes.

    Attributes:
        states: `(E, S + 1, nx)` joint states; rows `0..t` are valid, later rows are zero.
        t: `()` the current step (row `t` is the present state), the same for every
            episode; an array, so that compiled planning steps serve every step.
    """

    states: Float[Array, "E S1 nx"]
    t: Int[Array, ""]

    @property
    def current(self) -> Float[Array, "E nx"]:
        return jax.lax.dynamic_index_in_dim(self.states, self.t, axis=1, keepdims=False)

    def window(self, length: int) -> tuple[Float[Array, "E nx"], Float[Array, "E W nx"]]:
        """The last `length` steps: the state they start from `(E, nx)` (row `t - length`)
        and the states observed after it `(E, length, nx)` (rows `t - length + 1 .. t`),
        as `inverse_games.data` windows are cut. Before step `length` (no full window
        yet) it is the window starting at row 0; check `has_window(length)`. An episode
        shorter than one window is refused (`ValueError`): a planner that reads windows
        needs at least `length` simulation steps."""
        steps = self.states.shape[1] - 1
        if steps < length:
            raise ValueError(
                f"the episode has {steps} simulation steps, fewer than the planner's window of "
                f"{length}: simulate at least {length} steps (a study's `steps`, `--steps`)"
            )
        start = jnp.maximum(self.t - length, 0)
        first = jax.lax.dynamic_index_in_dim(self.states, start, axis=1, keepdims=False)
        seen = jax.lax.dynamic_slice_in_dim(self.states, start + 1, length, axis=1)
        return first, seen

    def has_window(self, length: int) -> Bool[Array, ""]:
        """Whether `length` steps have been observed."""
        return self.t >= length


class Belief(eqx.Module):
    """What a planner believed at one step: `K` weighted hypotheses of the hidden
    parameter (`scenario.truth` units), for one episode or batched.

    Attributes:
        hypotheses: `(..., K, d)`; a point estimate is `K = 1`.
        weights: `(..., K)`, summing to one.
    """

    hypotheses: Float[Array, "*B K d"]
    weights: Float[Array, "*B K"]


class Plan(eqx.Module):
    """A planner's output for a batch of `E` episodes at one step.

    Attributes:
        controls: `(E, T, nu_0)` the ego's planned controls; the first is applied, the
            rest are the fallback if the next steps' solves fail.
        ok: `(E,)` False where the planner's solve failed: the simulator then keeps
            executing the previous plan (or brakes) and counts the step.
        belief: the `Belief` the plan was made with, `(E, K, d)` hypotheses.
        iterations: `(E,)` Newton iterations of this step's solves (all of them).
    """

    controls: Float[Array, "E T nu"]
    ok: Bool[Array, " E"]
    belief: Belief
    iterations: Int[Array, " E"]


class AbstractPlanner(eqx.Module):
    """`plan(carry, history) -> (Plan, carry)` for a batch of episodes, with a carried
    state (warm starts, estimates).

    - `init(scenario, initial_states, true_params, *, key) -> carry`: `initial_states`
      `(E, nx)`, `true_params` the episodes' true game parameters (leaves `(E, ...)`),
      `key` one PRNG key per episode `(E, 2)` (so that an episode's random numbers do not
      depend on which batch it is simulated in).
      Only oracle planners (`GroundTruth`) may read their hidden part; planners that
      infer use the known part (e.g. the ego's own goal, via `scenario.with_hidden`).
    - `plan(carry, history, *, key) -> (Plan, carry)`: `key` is one key for the step.
    """

    @abc.abstractmethod
    def init(
        self,
        scenario: AbstractScenario,
        initial_states: Float[Array, "E nx"],
        true_params: PyTree,
        *,
        key: PRNGKeyArray,
    ) -> PyTree: ...

    @abc.abstractmethod
    def plan(
        self, carry: PyTree, history: History, *, key: PRNGKeyArray
    ) -> tuple[Plan, PyTree]: ...


def cached_game(scenario: AbstractScenario):
    """`scenario.game()`, built once per (hashable) scenario. Why: building a game traces
    its dynamics to check shapes (`TrajectoryGame.__check_init__`), milliseconds that a
    planning step would otherwise pay on every call."""
    try:
        return _cached_game(scenario)
    except TypeError:  # an unhashable user scenario: build it every time
        return scenario.game()


@functools.lru_cache(maxsize=32)
def _cached_game(scenario):
    return scenario.game()


class GameCarry(eqx.Module):
    """Carry of a planner that solves one ordinary game per step: its parameters
    `(E, ...)` and the warm start `(E, n_z)`."""

    params: PyTree
    warm: Float[Array, "E n_z"]


def solve_plan(
    scenario: AbstractScenario,
    carry: GameCarry,
    state: Float[Array, "E nx"],
    belief: Belief,
    solver: SemismoothNewton = STEP_SOLVER,
    *,
    devices=None,
) -> tuple[Plan, GameCarry]:
    """One warm-started batched solve of the ordinary game with `carry.params`: the
    `Plan` (ego controls of the equilibrium) and the carry with the shifted warm start
    (kept unchanged where the solve failed). `devices`: the episodes' solves are split
    over these (`solve_games`)."""
    sol = solve_games(
        cached_game(scenario),
        state,
        carry.params,
        warm_starts=carry.warm,
        solver=solver,
        accept=scenario.admissible,
        devices=devices,
    )
    warm = _next_warm(sol, carry.warm)
    plan = Plan(
        controls=sol.controls[0],
        ok=sol.converged,
        belief=belief,
        iterations=sol.iterations,
    )
    return plan, GameCarry(params=carry.params, warm=warm)


@eqx.filter_jit
def _next_warm(sol, old):
    """The shifted solution where it converged, the old warm start elsewhere (jitted:
    eager, the shift's slicing op by op costs a millisecond per step)."""
    new = jax.vmap(lambda s: s.shifted())(sol)
    return jnp.where(sol.converged[:, None], new, old)


class GroundTruth(AbstractPlanner):
    """The ego plays the game with the true parameters (the paper's GT planner)."""

    scenario: AbstractScenario

    def init(self, scenario, initial_states, true_params, *, key):
        del scenario, key
        one = jax.tree_util.tree_map(lambda a: a[0], true_params)
        n_z = self.scenario.game().mcp_size(initial_states.dtype, one)
        warm = jnp.zeros((initial_states.shape[0], n_z), initial_states.dtype)
        return GameCarry(params=true_params, warm=warm)

    def plan(self, carry, history, *, key):
        del key
        truth = jax.vmap(self.scenario.truth)(carry.params)[:, None, :]
        belief = Belief(hypotheses=truth, weights=jnp.ones(truth.shape[:2], truth.dtype))
        return solve_plan(self.scenario, carry, history.current, belief)
