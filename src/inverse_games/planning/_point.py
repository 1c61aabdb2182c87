"""The point-estimate belief planners: B-MAP and St-BP (the paper's baselines that use
the learned model, with a single hypothesis in the ordinary game).

- `BMAP`: the heaviest k-means cluster of B-PinE's belief (`_clusters._cluster`).
- `StaticPrior` (St-BP): one sample of the learned prior per episode, kept throughout.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import PyTree

from ..scenarios import AbstractScenario, flat_params
from ..simulation import AbstractPlanner, Belief, GameCarry, solve_plan
from ..solver import SemismoothNewton
from ._belief import _initial_hypotheses
from ._clusters import BeliefSettings, _cluster
from ._solver import PLAN_SOLVER


class BMAP(AbstractPlanner):
    """B-MAP: the heaviest k-means cluster's mean as a point estimate, in the ordinary
    game (same clustering as `BPinE`)."""

    scenario: AbstractScenario
    model: PyTree
    settings: BeliefSettings = BeliefSettings()

    def init(self, scenario, initial_states, true_params, *, key):
        del scenario
        n_ep, dtype = initial_states.shape[0], initial_states.dtype
        one = jax.tree_util.tree_map(lambda a: a[0], true_params)
        n_z = self.scenario.game().mcp_size(dtype, one)
        return (
            GameCarry(params=true_params, warm=jnp.zeros((n_ep, n_z), dtype)),
            flat_params(true_params),
            _initial_hypotheses(self.scenario, n_ep, self.settings.hypotheses, dtype),
            key,
        )

    def plan(self, carry, history, *, key):
        del key  # common random numbers, as in BPinE
        game_carry, known, previous, keys = carry
        hyps, weights = _cluster(self.model, self.settings, self.scenario, history, previous, keys)
        estimate, params = _map_params(self.scenario, known, hyps, weights)
        belief = Belief(hypotheses=estimate[:, None], weights=jnp.ones_like(weights[:, :1]))
        plan, game_carry = solve_plan(
            self.scenario,
            GameCarry(params=params, warm=game_carry.warm),
            history.current,
            belief,
            self.settings.solver,
            devices=self.settings.devices,
        )
        return plan, (game_carry, known, hyps, keys)


@eqx.filter_jit
def _map_params(scenario, known, hyps, weights):
    best = jnp.argmax(weights, axis=1)
    estimate = jnp.take_along_axis(hyps, best[:, None, None], axis=1)[:, 0]
    return estimate, jax.vmap(scenario.with_hidden)(known, estimate)


class StaticPrior(AbstractPlanner):
    """St-BP: one sample of the learned prior per episode, drawn at the start and kept
    for the whole episode, in the ordinary game."""

    scenario: AbstractScenario
    model: PyTree
    solver: SemismoothNewton = PLAN_SOLVER

    def init(self, scenario, initial_states, true_params, *, key):
        del scenario
        n_ep, dtype = initial_states.shape[0], initial_states.dtype
        goals = _prior_draws(self.model, key).astype(dtype)
        params = jax.vmap(self.scenario.with_hidden)(flat_params(true_params), goals)
        one = jax.tree_util.tree_map(lambda a: a[0], params)
        n_z = self.scenario.game().mcp_size(dtype, one)
        return GameCarry(params=params, warm=jnp.zeros((n_ep, n_z), dtype)), goals

    def plan(self, carry, history, *, key):
        del key
        game_carry, goals = carry
        belief = Belief(
            hypotheses=goals[:, None], weights=jnp.ones(goals.shape[:1] + (1,), goals.dtype)
        )
        plan, game_carry = solve_plan(
            self.scenario, game_carry, history.current, belief, self.solver
        )
        return plan, (game_carry, goals)


@eqx.filter_jit
def _prior_draws(model, keys):
    return jax.vmap(lambda k: model.sample_prior(1, key=k)[0])(keys)
