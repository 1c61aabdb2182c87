"""Maximum-likelihood inverse-game planners: R-MLE and BP-MLE (the paper's baselines).

At every simulation step with a full window of `scenario.horizon` observed steps, the
ego refines a point estimate of the hidden parameter by online projected gradient descent
on the window's observation mismatch, differentiating through the game solver (implicit
function theorem, `solve_games`), then plays the ordinary game with the estimate:

    loss(theta) = sum_{t, j} (observe(x_hat_t(theta))_j - observe(x_t)_j)^2,
    theta <- clip_box(theta - lr * clip(grad loss, -c, c)),

with `x_hat(theta)` the equilibrium from the window's initial state. The loss is the
authors' (AutoEncodingBayesianInverseGames.jl, `baselines/mle.jl`: `norm_sqr` of raw,
unnormalised observations, summed over the window). What we do differently from their
code, and why:

- The projection follows every step (they clamp at the start of the next gradient step,
  so the game of the plan can see an estimate outside the box).
- The stopping test is on the projected step `|theta_new - theta|_2 < tolerance` (theirs
  on the unprojected `lr * grad`): at an optimum on the box's edge their test never
  fires and every step's budget is spent.
- The window's initial state is taken as observed. Their code also descends on the
  opponent's part of it (rate 1e-3, clip 10) to absorb noise; our windows are the
  simulator's exact states.
- Before the first full window the ego plays the game with its initial estimate (in their
  script the ego followed the ground-truth solve for those steps).
- A failed window solve leaves that episode's estimate unchanged for the step and is
  counted (theirs re-solved cold and stopped after 4 failures).
"""

from __future__ import annotations

from typing import Literal

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int, PRNGKeyArray, PyTree

from ..games import shift_warm_start
from ..inference import StructuredVAE
from ..scenarios import AbstractScenario, flat_params
from ..simulation import AbstractPlanner, Belief, GameCarry, History, solve_plan
from ..solver import SemismoothNewton
from ._mle_descent import _bucket, _compact_step, _Descent, _gradient_step, window_loss  # noqa: F401
from ._solver import PLAN_SOLVER


class MLEConfig(eqx.Module):
    """Options of the maximum-likelihood planners (defaults: the paper's settings).

    Attributes:
        steps: at most this many projected-gradient steps per simulation step.
        learning_rate: gradient-descent step size (hidden units per loss gradient unit).
        clip: each gradient component is clipped to `[-clip, clip]` before the step.
        tolerance: an episode stops for this simulation step once its projected update's
            Euclidean norm (hidden units) is below this (that update is not applied, as in
            the authors' code).
        init: the first estimate: `"uniform"` in `scenario.hidden_box` (R-MLE) or one
            sample of a learned prior (BP-MLE).
        solver: options of every solve (window solves and the plan's; `PLAN_SOLVER`).
    """

    steps: int = eqx.field(default=10, static=True)
    learning_rate: float = 2.1e-2
    clip: float = 50.0
    tolerance: float = 1e-4
    init: Literal["uniform", "prior"] = eqx.field(default="uniform", static=True)
    solver: SemismoothNewton = PLAN_SOLVER

    def __check_init__(self):
        if isinstance(self.steps, bool) or not isinstance(self.steps, int) or self.steps < 1:
            raise ValueError(f"MLEConfig: steps must be an integer >= 1, got {self.steps!r}")
        for name in ("learning_rate", "clip"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and np.isfinite(value) and value > 0):
                raise ValueError(f"MLEConfig: {name} must be a positive number, got {value!r}")
        tol = self.tolerance
        if not (isinstance(tol, int | float) and np.isfinite(tol) and tol >= 0):
            raise ValueError(f"MLEConfig: tolerance must be a number >= 0, got {tol!r}")
        if self.init not in ("uniform", "prior"):
            raise ValueError(
                f"MLEConfig: init must be 'uniform' (R-MLE) or 'prior' (BP-MLE), got {self.init!r}"
            )
        if not isinstance(self.solver, SemismoothNewton):
            raise TypeError(
                f"MLEConfig: solver must be a SemismoothNewton, got {type(self.solver).__name__}"
            )


class MLECarry(eqx.Module):
    """What a maximum-likelihood planner carries between steps (`E` episodes).

    Attributes:
        known: `(E, P)` the episodes' flat game parameters; only their known part enters
            (through `scenario.with_hidden`, whose contract is that the hidden part of
            `known` does not influence the result), so the planner never reads the truth.
        estimate: `(E, d)` the current estimate (`scenario.truth` units).
        window_warm: `(E, n_z)` warm start of the next window solve (the last window
            equilibrium, shifted by one step; zeros before the first window).
        game: the plan's parameters (with the estimate) and warm start.
        gradient_steps: `(E,)` projected-gradient steps taken so far.
        window_failures: `(E,)` window solves that failed so far (no update those times).
        loss: `(E,)` the window loss at the last gradient evaluation (0 before any).
    """

    known: Float[Array, "E P"]
    estimate: Float[Array, "E d"]
    window_warm: Float[Array, "E n_z"]
    game: GameCarry
    gradient_steps: Int[Array, " E"]
    window_failures: Int[Array, " E"]
    loss: Float[Array, " E"]


@eqx.filter_jit
def _shift_window(scenario, known, estimate, warm):
    """The window warm starts advanced by one step (the next window starts one later)."""
    game = scenario.game()
    one = scenario.with_hidden(known[0], estimate[0])
    layout = tuple((b.owner, b.width) for b in game.constraint_layout(warm.dtype, one))
    return jax.vmap(lambda z: shift_warm_start(z, game.horizon, game.control_dims, layout))(warm)


@eqx.filter_jit
def _plan_inputs(scenario, known, estimate):
    """The plan game's parameters and the belief (one hypothesis, weight 1)."""
    params = jax.vmap(scenario.with_hidden)(known, estimate)
    weights = jnp.ones(estimate.shape[:1] + (1,), estimate.dtype)
    return params, Belief(hypotheses=estimate[:, None, :], weights=weights)


class MaximumLikelihood(AbstractPlanner):
    """Maximum-likelihood inverse-game planner (R-MLE / BP-MLE), batched over episodes.

    `plan` runs eagerly (a Python loop over gradient steps, each a jitted batched
    gradient step; the loop stops once every episode has stopped), so it is not itself
    jittable. Build with `MaximumLikelihood.uniform(scenario)` (R-MLE) or
    `MaximumLikelihood.from_prior(scenario, model)` (BP-MLE).

    Attributes:
        scenario: the scenario (its game, `observe`, `hidden_box`, `with_hidden`).
        config: `MLEConfig`.
        prior: the learned model whose `sample_prior` gives BP-MLE's first estimate
            (`None` for R-MLE).
    """

    scenario: AbstractScenario
    config: MLEConfig = MLEConfig()
    prior: StructuredVAE | None = None

    def __check_init__(self):
        if not isinstance(self.config, MLEConfig):
            raise TypeError(f"MaximumLikelihood: config must be an MLEConfig, got {self.config!r}")
        if self.config.init == "prior" and self.prior is None:
            raise ValueError("MaximumLikelihood: init='prior' (BP-MLE) needs a prior model")
        if self.config.init == "uniform" and self.prior is not None:
            raise ValueError(
                "MaximumLikelihood: a prior model was given but init='uniform' (R-MLE) would "
                "ignore it; use init='prior' (MaximumLikelihood.from_prior)"
            )
        if self.prior is not None:
            if not isinstance(self.prior, StructuredVAE):
                raise TypeError(
                    f"MaximumLikelihood: prior must be a StructuredVAE, got {type(self.prior)}"
                )
            d = len(self.scenario.hidden_box[0])
            if self.prior.hidden_dim != d:
                raise ValueError(
                    f"MaximumLikelihood: the prior samples {self.prior.hidden_dim}-dim hidden "
                    f"parameters, the scenario's are {d}-dim"
                )

    @classmethod
    def uniform(cls, scenario: AbstractScenario, **options) -> MaximumLikelihood:
        """R-MLE: first estimate uniform in the hidden box (`options`: `MLEConfig` fields)."""
        return cls(scenario, MLEConfig(init="uniform", **options))

    @classmethod
    def from_prior(
        cls, scenario: AbstractScenario, model: StructuredVAE, **options
    ) -> MaximumLikelihood:
        """BP-MLE: first estimate one sample of `model`'s learned prior."""
        return cls(scenario, MLEConfig(init="prior", **options), model)

    def init(self, scenario, initial_states, true_params, *, key) -> MLECarry:
        """The first estimate (uniform in the box, or one prior sample per episode) and
        zero warm starts. `true_params` is read only through `scenario.with_hidden`
        (flattened as the datasets store it, with the estimate in place of its hidden
        part): its contract is that the hidden part has no influence, so the planner
        never uses the truth."""
        del scenario  # the planner's own scenario is used (as GroundTruth)
        x = jnp.asarray(initial_states)
        lo, hi = (jnp.asarray(b, x.dtype) for b in self.scenario.hidden_box)
        if self.config.init == "uniform":
            estimate = jax.vmap(lambda k: jax.random.uniform(k, lo.shape, x.dtype, lo, hi))(key)
        else:
            draws = jax.vmap(lambda k: self.prior.sample_prior(1, key=k)[0])(key)
            estimate = jnp.clip(draws.astype(x.dtype), lo, hi)
        return self.init_from(x, true_params, estimate)

    def init_from(
        self,
        initial_states: Float[Array, "E nx"],
        true_params: PyTree,
        estimate: Float[Array, "E d"],
    ) -> MLECarry:
        """A carry with a given first estimate `(E, d)` (projected into the box). Only the
        known part of `true_params` is used (see `MLECarry.known`)."""
        x = jnp.asarray(initial_states)
        lo, hi = (jnp.asarray(b, x.dtype) for b in self.scenario.hidden_box)
        estimate = jnp.asarray(estimate, x.dtype)
        if estimate.shape != (x.shape[0], lo.shape[0]):
            raise ValueError(
                f"MaximumLikelihood: estimate has shape {estimate.shape}, expected "
                f"({x.shape[0]}, {lo.shape[0]})"
            )
        estimate = jnp.clip(estimate, lo, hi)
        known = flat_params(true_params).astype(x.dtype)
        one = self.scenario.with_hidden(known[0], estimate[0])
        n_z = self.scenario.game().mcp_size(x.dtype, one)
        zeros = jnp.zeros((x.shape[0], n_z), x.dtype)
        counts = jnp.zeros((x.shape[0],), jnp.int32)
        params = jax.vmap(self.scenario.with_hidden)(known, estimate)
        return MLECarry(
            known=known,
            estimate=estimate,
            window_warm=zeros,
            game=GameCarry(params=params, warm=zeros),
            gradient_steps=counts,
            window_failures=counts,
            loss=jnp.zeros((x.shape[0],), x.dtype),
        )

    def estimate(self, carry: MLECarry, history: History) -> tuple[MLECarry, Int[Array, " E"]]:
        """Up to `config.steps` projected-gradient steps on the last window (if a full
        one has been observed): the new carry (its `game` not yet updated) and the Newton
        iterations `(E,)` of the window solves of episodes still descending."""
        n_ep = carry.estimate.shape[0]
        horizon = self.scenario.horizon
        if not bool(history.has_window(horizon)):  # a host check: `plan` runs eagerly
            return carry, jnp.zeros((n_ep,), jnp.int32)
        first, seen = history.window(horizon)
        zeros = jnp.zeros((n_ep,), jnp.int32)
        state = _Descent(
            estimate=carry.estimate,
            warm=carry.window_warm,
            active=jnp.ones((n_ep,), bool),
            iterations=zeros,
            steps=zeros,
            failures=zeros,
            loss=carry.loss,
        )
        cfg = self.config
        rates = tuple(
            jnp.asarray(v, first.dtype) for v in (cfg.learning_rate, cfg.clip, cfg.tolerance)
        )
        for _ in range(cfg.steps):
            active = int(jnp.sum(state.active))
            if active == 0:
                break
            size = _bucket(active, n_ep)
            if size == n_ep:
                state = _gradient_step(
                    self.scenario, cfg.solver, rates, carry.known, first, seen, state
                )
            else:
                state = _compact_step(
                    self.scenario, cfg.solver, rates, carry.known, first, seen, state, size
                )
        new = eqx.tree_at(
            lambda c: (c.estimate, c.window_warm, c.gradient_steps, c.window_failures, c.loss),
            carry,
            (
                state.estimate,
                _shift_window(self.scenario, carry.known, state.estimate, state.warm),
                carry.gradient_steps + state.steps,
                carry.window_failures + state.failures,
                state.loss,
            ),
        )
        return new, state.iterations

    def plan(self, carry: MLECarry, history: History, *, key: PRNGKeyArray):
        """`estimate`, then one warm-started solve of the game with the estimate from the
        current state. The `Plan`'s belief is the estimate (`K = 1`, weight 1), `ok` the
        plan solve's convergence, `iterations` the plan's and the window solves'."""
        del key  # deterministic given the carry
        carry, window_iterations = self.estimate(carry, history)
        params, belief = _plan_inputs(self.scenario, carry.known, carry.estimate)
        # `solve_plan` is called as `GroundTruth` calls it (not inside a jit of ours): its
        # batched solve is then the very compilation the simulator's own solves use.
        game = GameCarry(params=params, warm=carry.game.warm)
        plan, game = solve_plan(self.scenario, game, history.current, belief, self.config.solver)
        plan = eqx.tree_at(lambda p: p.iterations, plan, plan.iterations + window_iterations)
        return plan, eqx.tree_at(lambda c: c.game, carry, game)
