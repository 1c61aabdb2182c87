"""The planner interface: how the ego chooses its control from what it has observed."""

from __future__ import annotations

import abc

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int, PRNGKeyArray, PyTree

from ..games import solve_game
from ..scenarios import AbstractScenario


class History(eqx.Module):
    """What the ego has observed in one episode so far.

    Attributes:
        states: `(S + 1, nx)` joint states; rows `0..t` are valid, later rows are zero.
        t: the current step (row `t` is the present state).
    """

    states: Float[Array, "S1 nx"]
    t: Int[Array, ""]

    @property
    def current(self) -> Float[Array, " nx"]:
        return self.states[self.t]


class AbstractPlanner(eqx.Module):
    """`plan(history) -> ego controls`, with a carried state (warm starts, beliefs).

    Acts on one episode; the simulator vmaps it over episodes, so everything must be
    JAX-traceable and fixed-shape.

    - `init(scenario, initial_state, true_params, *, key) -> carry`: `true_params` are the
      episode's true game parameters. Only oracle planners (`GroundTruth`) may read their
      hidden part; inference-based planners use the known part (e.g. the ego's own goal).
    - `plan(carry, history, *, key) -> (ego_controls (nu_0,), carry, ok)`: `ok` is False
      when the planner's own solve failed; the simulator then applies the previous plan
      (or brakes) and counts the step.
    """

    @abc.abstractmethod
    def init(
        self,
        scenario: AbstractScenario,
        initial_state: Array,
        true_params: PyTree,
        *,
        key: PRNGKeyArray,
    ) -> PyTree: ...

    @abc.abstractmethod
    def plan(
        self, carry: PyTree, history: History, *, key: PRNGKeyArray
    ) -> tuple[Float[Array, " nu"], PyTree, Bool[Array, ""]]: ...


class GroundTruth(AbstractPlanner):
    """The ego plays the game with the true parameters (the paper's GT planner)."""

    scenario: AbstractScenario

    def init(self, scenario, initial_state, true_params, *, key):
        del scenario, key
        n_z = _n_z(self.scenario, true_params, initial_state.dtype)
        return true_params, jnp.zeros((n_z,), initial_state.dtype)

    def plan(self, carry, history, *, key):
        del key
        params, warm = carry
        sol = solve_game(self.scenario.game(), history.current, params, warm_start=warm)
        warm = jnp.where(sol.converged, sol.shifted(), warm)
        return sol.controls[0][0], (params, warm), sol.converged


def _n_z(scenario: AbstractScenario, params, dtype) -> int:
    return scenario.game().mcp_size(dtype, params)
