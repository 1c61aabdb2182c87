"""B-PinE, the planner of the paper's section "Uncertainty-Aware Motion Planning" (its belief
clusters, shared with the point-estimate planners of `_point.py`, are in `_clusters.py`).

- `BPinE`: at every step, posterior samples from the belief model given the last
  observed window, clustered by k-means into `K` hypotheses (cluster shares and means),
  planned against with a `K`-hypothesis contingency game.
- `_point.BMAP`: the same clusters, but only the heaviest one's mean, in the ordinary
  game; `_point.StaticPrior` (St-BP): one sample of the learned prior per episode.

Before a full observation window exists (the first `T` steps) the belief is the learned
prior (samples of `model.sample_prior`).

Common random numbers: each episode draws its posterior samples and k-means seeds with
the same key at every step (a key fixed when the episode starts). The samples are then a
smooth function of the observed window, so the hypotheses move smoothly from step to
step and the warm-started solves stay short; fresh keys every step made the clusters of
a unimodal posterior jitter by their sampling noise.

A belief model is anything with `sample_posterior(observation (k,), n, *, key) -> (n, d)`
and `sample_prior(n, *, key) -> (n, d)` in the scenario's hidden units (a trained
`inverse_games.inference.StructuredVAE`, or a user's own), so that other belief models
(particle filters, multi-modal VAEs) plug into the same planners.
"""

from __future__ import annotations

import functools
from typing import Literal

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int, PyTree

from ..games import ContingencyGame, ContingencyParams, solve_games
from ..scenarios import AbstractScenario, flat_params
from ..simulation import AbstractPlanner, Belief, Plan
from ._clusters import BeliefSettings, _cluster
from ._equilibria import alternative_starts, select
from ._perception import AbstractPerception


class BeliefCarry(eqx.Module):
    """Carry of the belief planners: the episodes' flat known parameters `(E, P)`, the
    warm start `(E, n_z)`, the last hypotheses `(E, K, d)` and their weights `(E, K)`
    (before the `min_weight` floor; zeros before the first step), branching times `(E,)`
    and the episodes' sampling keys `(E, ...)` (common random numbers); with
    `equilibria="observed"`, the alternative chain's warm start `(E, n_z)` and whether it
    restarts from braking `(E,)` (`_equilibria`)."""

    known: Float[Array, "E P"]
    warm: Float[Array, "E n_z"]
    hypotheses: Float[Array, "E K d"]
    weights: Float[Array, "E K"]
    branching: Int[Array, " E"]
    keys: Array
    looks: PyTree = None
    warm_alt: Float[Array, "E n_z"] | None = None
    restart_alt: Bool[Array, " E"] | None = None


def _initial_hypotheses(scenario, n_ep, k, dtype):
    """Spread over the hidden box (only to order the first clusters)."""
    lo, hi = (jnp.asarray(b, dtype) for b in scenario.hidden_box)
    frac = (jnp.arange(k, dtype=dtype) + 0.5) / k
    return jnp.broadcast_to(lo + frac[:, None] * (hi - lo), (n_ep, k, lo.shape[0]))


class BPinE(AbstractPlanner):
    """B-PinE: a contingency game over `K` hypotheses clustered from posterior samples.

    Attributes:
        scenario: the scenario (its game is the base of the contingency game).
        model: a belief model (see the module docstring).
        settings: `BeliefSettings`.
        branching_time: `"horizon"` (default, as the authors' code: all ego controls
            shared, one plan robust to every hypothesis), an int `0..T`, or
            `"divergence"`: the first step at which the opponent's plans under the
            hypotheses, predicted by the previous step's contingency solution, are more
            than `divergence_distance` apart (when an observer could tell them apart; the
            contingency-games paper's idea of branching when the belief resolves), at
            least 1.
        divergence_distance: the distance of `"divergence"` (scenario length units).
        prune_weight: a cluster lighter than this is merged into the heaviest one (its
            hypothesis replaced by the heaviest's, its weight added to it). Why: a few
            outlying samples make a far, tiny cluster late in an episode (a left-turn goal
            for an opponent that has gone straight), whose branch is a hard game that
            barely moves the ego's plan; such solves failed and held up the whole batch.
            0 keeps every cluster (the paper's setting).
        merge_distance: a cluster whose hypothesis lies within this distance of the
            heaviest one's is merged into it, as a light one is; in units of the
            hidden box's diagonal (scale-free: 0.1 is 0.097 on the intersection, whose
            intents are 0.85 apart, and 2 on the highway, 8 apart). Why:
            k-means always returns `K` clusters, so once the posterior has one mode it
            is cut into halves a few hundredths apart, which are not different intents;
            the contingency game over them is a perturbed copy of the ordinary game,
            whose solves were seen to reach another equilibrium (the ego going first
            where the opponent, and GT, expect it to yield). Measured on the S1 study's
            trials: see docs/belief.md. 0 merges none (the paper's planner).
        min_weight: hypothesis weights are floored at this and renormalised: a branch
            of nearly zero weight has a nearly zero cost Hessian after branching.
        hedge_memory: `m` in `[0, 1)`. A hypothesis whose new cluster share is below `m`
            times its last weight keeps its last goal with that decayed weight (then
            renormalised), so a hedge fades over a few steps instead of vanishing in
            one. Why: in the intersection's "opponent first" trials the ego and the
            opponent play chicken; B-PinE slows while it hedges, and when a small
            cluster empties at once it accelerates just as the opponent goes, which is
            worse than never hedging. 0 (default, the paper's planner) uses the shares
            as they are.
        risk_aversion: `lambda >= 0` of the contingency game's entropic risk over the
            hypotheses (`ContingencyParams.risk`, 1 / cost units): every stage's cost is
            `(1 / lambda) log sum_k w_k exp(lambda c_k,t)` instead of the expected
            `sum_k w_k c_k,t`. Why: the expected cost gives a hypothesis of weight 0.3
            only 30% of its collision penalty, so a hedge against the opponent going
            first is a weak one; risk aversion weighs a branch by how costly it is as
            well as by its weight. 0 (default, the paper's planner) is the expected cost.
        equilibria: `"observed"` (default): a second chain of solves, restarted with
            the ego braking, and each step the solution whose prediction of the other
            players' next step fits their observed motion is executed (`_equilibria`).
            Why: in S1 the ego's and the opponent's solves reached different equilibria
            of the crossing (both going first); on the S1 study's trials this cut
            B-PinE's collisions by about two thirds (docs/belief.md). `"tracked"` (the
            paper's planner): the equilibrium reached from the warm start is executed,
            one solve per step.
        perception: the ego's camera (`_perception.CameraPerception`): its features of
            every step's frame go to the belief model with the window (a model that
            reads them, `MultiModalVAE`); `None` (default), trajectories only.
    """

    scenario: AbstractScenario
    model: PyTree
    settings: BeliefSettings = BeliefSettings()
    branching_time: int | Literal["horizon", "divergence"] = eqx.field(
        default="horizon", static=True
    )
    divergence_distance: float = 0.05
    prune_weight: float = 0.02
    merge_distance: float = 0.1
    min_weight: float = 0.01
    hedge_memory: float = 0.0
    risk_aversion: float = 0.0
    equilibria: Literal["tracked", "observed"] = eqx.field(default="observed", static=True)
    perception: AbstractPerception | None = None

    def __check_init__(self):
        T = self.scenario.horizon
        if isinstance(self.branching_time, str):
            if self.branching_time not in ("horizon", "divergence"):
                raise ValueError(
                    "BPinE: branching_time must be 'horizon', 'divergence' or an int in "
                    f"0..{T}, got {self.branching_time!r}"
                )
        elif (
            not isinstance(self.branching_time, int | np.integer)
            or isinstance(self.branching_time, bool)
            or not 0 <= int(self.branching_time) <= T
        ):
            raise ValueError(f"BPinE: branching_time must be in 0..{T}, got {self.branching_time}")
        if not 0 <= self.min_weight < 1 / self.settings.hypotheses:
            raise ValueError(f"BPinE: min_weight must be in [0, 1/K), got {self.min_weight}")
        if not 0 <= self.prune_weight < 1 / self.settings.hypotheses:
            raise ValueError(f"BPinE: prune_weight must be in [0, 1/K), got {self.prune_weight}")
        if not 0 <= self.hedge_memory < 1:
            raise ValueError(f"BPinE: hedge_memory must be in [0, 1), got {self.hedge_memory}")
        if not (np.isfinite(self.merge_distance) and self.merge_distance >= 0):
            raise ValueError(f"BPinE: merge_distance must be >= 0, got {self.merge_distance}")
        if not (np.isfinite(self.risk_aversion) and self.risk_aversion >= 0):
            raise ValueError(f"BPinE: risk_aversion must be >= 0, got {self.risk_aversion}")
        if self.equilibria not in ("tracked", "observed"):
            raise ValueError(
                f"BPinE: equilibria must be 'tracked' or 'observed', got {self.equilibria!r}"
            )

    @property
    def shared_plan(self) -> bool:
        """Branching at the horizon, always: the cheaper single-plan contingency game."""
        return self.branching_time == "horizon" or self.branching_time == self.scenario.horizon

    @property
    def contingency(self) -> ContingencyGame:
        return _contingency(self.scenario, self.settings.hypotheses, self.shared_plan)[0]

    @property
    def assembled(self):
        """The contingency game as a `TrajectoryGame` (built once per scenario)."""
        return _contingency(self.scenario, self.settings.hypotheses, self.shared_plan)[1]

    def _tb0(self) -> int:
        return (
            self.scenario.horizon
            if isinstance(self.branching_time, str)
            else int(self.branching_time)
        )

    def init(self, scenario, initial_states, true_params, *, key):
        n_ep, dtype = initial_states.shape[0], initial_states.dtype
        known = flat_params(true_params)
        hyps = _initial_hypotheses(self.scenario, n_ep, self.settings.hypotheses, dtype)
        one = self._params(known[:1], hyps[:1], jnp.full((1, hyps.shape[1]), 1.0 / hyps.shape[1]))
        one = jax.tree_util.tree_map(lambda a: a[0], one)
        n_z = self.assembled.mcp_size(dtype, one)
        return BeliefCarry(
            known=known,
            warm=jnp.zeros((n_ep, n_z), dtype),
            hypotheses=hyps,
            weights=jnp.zeros(hyps.shape[:2], dtype),
            branching=jnp.full((n_ep,), self._tb0(), jnp.int32),
            keys=key,  # one key per episode (the simulator's `planner_keys`)
            looks=None
            if self.perception is None
            else self.perception.init(scenario, initial_states, true_params, key=key),
            **(
                {}
                if self.equilibria == "tracked"
                else {
                    "warm_alt": jnp.zeros((n_ep, n_z), dtype),
                    "restart_alt": jnp.ones((n_ep,), bool),
                }
            ),
        )

    def pruned(self, hypotheses, weights):
        """`(E, K, d)` hypotheses and `(E, K)` weights with the clusters lighter than
        `prune_weight`, or within `merge_distance` of it, merged into the heaviest."""
        heavy = jnp.argmax(weights, axis=-1)
        best = jnp.take_along_axis(hypotheses, heavy[:, None, None], axis=1)
        lo, hi = (np.asarray(b, float) for b in self.scenario.hidden_box)
        radius = self.merge_distance * float(np.linalg.norm(hi - lo))
        near = jnp.linalg.norm(hypotheses - best, axis=-1) <= radius
        small = (weights < self.prune_weight) | (near & (self.merge_distance > 0))
        hyps = jnp.where(small[..., None], best, hypotheses)
        moved = jnp.sum(jnp.where(small, weights, 0.0), axis=-1)
        w = jnp.where(small, 0.0, weights)
        w = w + jax.nn.one_hot(heavy, weights.shape[-1], dtype=w.dtype) * moved[:, None]
        return hyps, w

    def _params(self, known, hypotheses, weights) -> ContingencyParams:
        w = jnp.maximum(weights, self.min_weight)
        w = w / jnp.sum(w, axis=-1, keepdims=True)
        params = jax.vmap(jax.vmap(self.scenario.with_hidden, in_axes=(None, 0)))(known, hypotheses)
        risk = None  # the expected cost, exactly (the paper's)
        if self.risk_aversion > 0:
            risk = jnp.full(w.shape[:-1], self.risk_aversion, w.dtype)
        return ContingencyParams(weights=w, params=params, risk=risk)

    def plan(self, carry, history, *, key):
        del key  # common random numbers: the episode's own keys
        features = None
        if self.perception is not None:  # on the host: render, then the backbone
            now = int(history.t)
            features = self.perception.features(carry.looks, history.current, now)
        hyps, weights = _cluster(
            self.model, self.settings, self.scenario, history, carry.hypotheses, carry.keys,
            features,
        )  # fmt: skip
        hyps, weights, cparams = _game_inputs(
            self, carry.known, hyps, weights, carry.hypotheses, carry.weights
        )
        sol, carry = self.solve(carry, history, cparams)
        return _bpine_outputs(self, sol, carry, hyps, weights)

    def solve(self, carry, history, cparams):
        """The contingency solve of every episode from `history.current`; with
        `equilibria="observed"` also the alternative chain's, and the selection between
        them (`_equilibria`). Returns the executed solution and the carry with the
        alternative chain advanced."""
        cgame = self.contingency
        x = _initial_states(cgame, history.current, carry.branching)

        def run(warm):
            return solve_games(
                self.assembled,
                x,
                cparams,
                warm_starts=warm,
                solver=self.settings.solver,
                accept=cgame.accept(self.scenario.admissible),
                devices=self.settings.devices,
            )

        sol = run(carry.warm)
        if self.equilibria == "tracked":
            return sol, carry
        now, t = history.current, int(history.t)
        starts = alternative_starts(self, carry.warm_alt, carry.restart_alt, now)
        prev = history.states[:, t - 1] if t > 0 else now
        sol, other, _, restart = select(
            self, sol, run(starts), cparams.weights, prev, now, jnp.asarray(t > 0)
        )
        warm_alt = _shifted(other)
        return sol, eqx.tree_at(lambda c: (c.warm_alt, c.restart_alt), carry, (warm_alt, restart))


@eqx.filter_jit
def _shifted(sol):
    return jax.vmap(lambda s: s.shifted())(sol)


def _contingency(scenario, hypotheses: int, shared_plan: bool):
    """The contingency game and its assembled `TrajectoryGame`, cached per scenario
    (building them traces the dynamics: milliseconds per planning step otherwise)."""
    try:
        return _cached_contingency(scenario, hypotheses, shared_plan)
    except TypeError:  # an unhashable user scenario
        return _build_contingency(scenario, hypotheses, shared_plan)


def _build_contingency(scenario, hypotheses, shared_plan):
    cgame = ContingencyGame(scenario.game(), hypotheses, shared_plan=shared_plan)
    return cgame, cgame.game


_cached_contingency = functools.lru_cache(maxsize=32)(_build_contingency)


@eqx.filter_jit
def _initial_states(cgame: ContingencyGame, states, branching):
    if cgame.shared_plan:
        return jax.vmap(cgame.initial_state)(states)
    return jax.vmap(cgame.initial_state)(states, branching)


def held(hypotheses, weights, last_hypotheses, last_weights, memory):
    """`BPinE.hedge_memory`: where a share `weights` `(E, K)` is below `memory` times
    `last_weights`, the last hypothesis with the decayed weight; renormalised."""
    decayed = memory * last_weights
    keep = weights < decayed
    hyps = jnp.where(keep[..., None], last_hypotheses, hypotheses)
    w = jnp.where(keep, decayed, weights)
    return hyps, w / jnp.sum(w, axis=-1, keepdims=True)


@eqx.filter_jit
def _game_inputs(planner, known, hyps, weights, last_hyps, last_weights):
    """Held, pruned hypotheses and weights, and the contingency game's parameters
    (jitted: the nested vmap of `with_hidden` op by op would cost every planning step)."""
    hyps, weights = held(hyps, weights, last_hyps, last_weights, planner.hedge_memory)
    hyps, weights = planner.pruned(hyps, weights)
    return hyps, weights, planner._params(known, hyps, weights)


@eqx.filter_jit
def _bpine_outputs(planner: BPinE, sol, carry, hyps, weights):
    cgame = planner.contingency
    branches = jax.vmap(cgame.branches)(sol.trajectory)
    ok = sol.converged
    # The executed plan: the heaviest branch (identical to all others up to t_b).
    heaviest = jnp.argmax(weights, axis=1)
    ego = jnp.take_along_axis(branches.controls[0], heaviest[:, None, None, None], axis=1)[:, 0]
    warm = jnp.where(ok[:, None], jax.vmap(lambda s: s.shifted())(sol), carry.warm)
    branching = carry.branching
    if planner.branching_time == "divergence":
        opp = branches.states[1][..., 1:, :2]  # (E, K, T, 2)
        spread = jnp.max(jnp.linalg.norm(opp - opp[:, :1], axis=-1), axis=1)  # (E, T)
        apart = spread > planner.divergence_distance
        first = jnp.where(jnp.any(apart, axis=1), jnp.argmax(apart, axis=1) + 1, spread.shape[1])
        # The prediction is one step old at the next solve.
        branching = jnp.where(ok, jnp.maximum(first - 1, 1), branching).astype(jnp.int32)
    plan = Plan(
        controls=ego,
        ok=ok,
        belief=Belief(hypotheses=hyps, weights=weights),
        iterations=sol.iterations,
    )
    carry = BeliefCarry(
        known=carry.known,
        warm=warm,
        hypotheses=hyps,
        weights=weights,
        branching=branching,
        keys=carry.keys,
        looks=carry.looks,
        warm_alt=carry.warm_alt,
        restart_alt=carry.restart_alt,
    )
    return plan, carry
