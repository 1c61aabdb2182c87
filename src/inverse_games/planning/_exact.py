"""An exact-belief planner: B-PinE whose hypotheses come from the Bayesian posterior under
the true prior, filtered online on a grid of hidden parameters.

It separates the two sources of a belief planner's failures: with the exact belief, what
remains is the planner's. Per episode the belief is a weight on each of `G` fixed grid
points (`GridBelief`: one regular grid per component of the true prior, over its mean
+- `span` standard deviations). At every step each point's weight is multiplied by the
likelihood of the step just observed,

    p(x_t | x_{t-1}, theta) = N(observe(x_t); observe(x_hat_t(theta)), noise^2),

with `x_hat_t(theta)` the state the opponent's equilibrium control from `x_{t-1}` under
`theta` leads to (the opponent plays receding-horizon equilibria: this one-step model is
exact for it) and the ego's own part taken from `x_t` (the ego's motion is its planner's,
not the game's, so it carries no evidence). The posterior after `t` steps is the prior
times every step's likelihood: it uses the whole history, not a window. The hypotheses
are then made exactly as B-PinE's: `samples` draws from the grid posterior (a point by its
weight, uniform within its cell), k-means, the contingency game.

Cost: one game solve per episode, step and grid point still in play (warm-started from
the point's previous solution), on top of B-PinE's. A point whose weight falls more than
`prune_nats` below its episode's heaviest (`e^-25 = 1.4e-11` of it by default) is dropped
for the rest of the episode: the posterior concentrates within a few steps, after which
a handful of the `G` points are solved instead of all of them (the cost of a 50-trial
chunk fell from over 30 minutes to minutes on 2 cores). The points in play are gathered
on the host and padded to a power of two, so a few batch sizes are compiled.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, PRNGKeyArray

from ..games import shift_warm_start, solve_games
from ..scenarios import GoalMixture
from ._belief import BeliefCarry, BPinE, _bpine_outputs, _game_inputs
from ._clusters import cluster

_cluster = eqx.filter_jit(cluster)


class GridBelief(eqx.Module):
    """The prior's mass on a grid of hidden parameters covering each mixture component.

    Attributes:
        points: `(G, d)` cell centres; the grid of component `c` spans its mean +- `span`
            of its standard deviations (clipped to the prior's box), `size` cells per axis.
        widths: `(G, d)` each cell's widths (for sampling uniformly inside it).
        log_prior: `(G,)` log prior mass of each cell (density at the centre times the
            cell's volume), normalised.
    """

    points: Float[Array, "G d"]
    widths: Float[Array, "G d"]
    log_prior: Float[Array, " G"]

    @classmethod
    def from_mixture(cls, mixture: GoalMixture, *, size: int = 12, span: float = 4.0):
        """Grids of `size` cells per axis over each component of `mixture`. The
        components' grids must not overlap (their cells would count mass twice)."""
        if size < 1 or not span > 0:
            raise ValueError(f"GridBelief: need size >= 1 and span > 0, got {size}, {span}")
        lo_box, hi_box = (np.asarray(b, np.float64) for b in mixture.box)
        points, widths, boxes = [], [], []
        for mean, std in zip(mixture.means, mixture.stds, strict=True):
            mean, std = np.asarray(mean, np.float64), np.asarray(std, np.float64)
            lo = np.maximum(mean - span * std, lo_box)
            hi = np.minimum(mean + span * std, hi_box)
            for a, b in boxes:
                if np.all(lo < b) and np.all(a < hi):
                    raise ValueError("GridBelief: the components' grids overlap; lower span")
            boxes.append((lo, hi))
            w = (hi - lo) / size
            axes = [lo[i] + w[i] * (np.arange(size) + 0.5) for i in range(len(lo))]
            mesh = np.meshgrid(*axes, indexing="ij")
            pts = np.stack([m.ravel() for m in mesh], axis=1)
            points.append(pts)
            widths.append(np.broadcast_to(w, pts.shape))
        points, widths = np.concatenate(points), np.concatenate(widths)
        mean, std = np.asarray(mixture.means), np.asarray(mixture.stds)
        x = points[:, None, :]
        log_c = -0.5 * np.sum(((x - mean) / std) ** 2 + np.log(2 * np.pi * std**2), axis=-1)
        log_density = np.logaddexp.reduce(log_c + np.log(mixture.weights), axis=1)
        log_mass = log_density + np.sum(np.log(widths), axis=1)
        log_mass -= np.logaddexp.reduce(log_mass)
        return cls(jnp.asarray(points), jnp.asarray(widths), jnp.asarray(log_mass))

    @property
    def size(self) -> int:
        return self.points.shape[0]

    def sample(self, log_weights: Float[Array, " G"], n: int, *, key: PRNGKeyArray):
        """`n` draws `(n, d)` from the grid posterior with log weights `(G,)`."""
        k1, k2 = jax.random.split(key)
        cell = jax.random.categorical(k1, log_weights, shape=(n,))
        u = jax.random.uniform(k2, (n, self.points.shape[1]), dtype=self.points.dtype) - 0.5
        return self.points[cell] + u * self.widths[cell]


class ExactCarry(eqx.Module):
    """B-PinE's carry, plus the filter: log posterior weights `(E, G)` and each grid
    point's warm start `(E, G, n_z)`."""

    belief: BeliefCarry
    log_weights: Float[Array, "E G"]
    grid_warm: Float[Array, "E G n_z"]


class ExactBPinE(BPinE):
    """B-PinE with the exact belief: see the module docstring. `model` is unused (give
    `None`); `grid` is the prior on its grid, `noise` the likelihood's standard
    deviation of each observed number (scenario units), `prune_nats` how far below its
    episode's heaviest point a point's log weight may fall before it is dropped (`inf`
    keeps every point), `slots` the work-queue width of the filter's solves."""

    grid: GridBelief | None = None
    noise: float = 0.01
    prune_nats: float = 25.0
    slots: int = eqx.field(default=256, static=True)

    def __check_init__(self):
        if self.grid is None:
            raise ValueError("ExactBPinE: give grid=GridBelief.from_mixture(scenario.hidden_prior)")
        if not self.noise > 0:
            raise ValueError(f"ExactBPinE: noise must be positive, got {self.noise}")
        if not self.prune_nats > 0:
            raise ValueError(f"ExactBPinE: prune_nats must be positive, got {self.prune_nats}")

    def init(self, scenario, initial_states, true_params, *, key):
        carry = super().init(scenario, initial_states, true_params, key=key)
        n_ep, g = initial_states.shape[0], self.grid.size
        game = self.scenario.game()
        dtype = initial_states.dtype
        params = self.scenario.with_hidden(carry.known[0], self.grid.points[0])
        n_z = game.mcp_size(dtype, params)
        log_w = jnp.broadcast_to(self.grid.log_prior.astype(dtype), (n_ep, g))
        return ExactCarry(carry, log_w, jnp.zeros((n_ep, g, n_z), dtype))

    def plan(self, carry: ExactCarry, history, *, key):
        del key
        log_w, grid_warm = carry.log_weights, carry.grid_warm
        if int(history.t) > 0:
            log_w, grid_warm = _filter_step(self, carry, history)
        belief = carry.belief
        samples = _grid_samples(self.grid, self.settings.samples, log_w, belief.keys)
        hyps, weights = _cluster(self.settings, samples, belief.hypotheses, belief.keys)
        hyps, weights, cparams = _game_inputs(
            self, belief.known, hyps, weights, belief.hypotheses, belief.weights
        )
        sol, belief = self.solve(belief, history, cparams)
        plan, belief = _bpine_outputs(self, sol, belief, hyps, weights)
        return plan, ExactCarry(belief, log_w, grid_warm)


@eqx.filter_jit
def _grid_samples(grid, n, log_w, keys):
    return jax.vmap(lambda lw, k: grid.sample(lw, n, key=jax.random.split(k)[0]))(log_w, keys)


def _filter_step(planner: ExactBPinE, carry: ExactCarry, history):
    """Multiply every grid point's weight by the likelihood of the last observed step."""
    prev = jax.lax.dynamic_index_in_dim(history.states, history.t - 1, axis=1, keepdims=False)
    return _filter_update(planner, carry, prev, history.current)


def _filter_update(planner: ExactBPinE, carry: ExactCarry, prev, now):
    """The filter's step from states `prev` to `now` `(E, n_x)`: the points still in play
    (within `prune_nats` of their episode's heaviest) gathered on the host, padded to a
    power of two with copies of the first (identical work, identical results), solved."""
    log_w = np.asarray(carry.log_weights)
    alive = log_w > log_w.max(axis=1, keepdims=True) - planner.prune_nats
    idx = np.flatnonzero(alive.ravel())
    size = max(64, 1 << int(np.ceil(np.log2(len(idx)))))
    idx = np.concatenate([idx, np.full(size - len(idx), idx[0])]).astype(np.int32)
    return _filter_kernel(planner, carry, prev, now, jnp.asarray(idx))


@eqx.filter_jit
def _filter_kernel(planner: ExactBPinE, carry: ExactCarry, prev, now, idx):
    scenario, grid = planner.scenario, planner.grid
    game = scenario.game()
    n_ep, g = carry.log_weights.shape
    ep, point = idx // g, idx % g
    params = jax.vmap(scenario.with_hidden)(
        carry.belief.known[ep], grid.points.astype(prev.dtype)[point]
    )
    x0 = prev[ep]
    warm_all = carry.grid_warm.reshape(n_ep * g, -1)
    sol = solve_games(
        game,
        x0,
        params,
        warm_starts=warm_all[idx],
        slots=planner.slots,
        solver=planner.settings.solver,
        accept=scenario.admissible,
        devices=planner.settings.devices,
    )
    u = jnp.concatenate([c[:, 0] for c in sol.controls], axis=-1)  # first joint controls
    x_hat = jax.vmap(game.step)(x0, u)
    # The ego's own part is what it did (its planner's motion, no evidence on theta).
    ego = game.state_dims[0]
    x_hat = x_hat.at[:, :ego].set(now[ep][:, :ego])
    seen = jax.vmap(scenario.observe)(now[ep][:, None])
    pred = jax.vmap(scenario.observe)(x_hat[:, None])
    r = ((seen - pred) / planner.noise).reshape(idx.shape[0], -1)
    ll = jnp.where(sol.converged, -0.5 * jnp.sum(r**2, axis=1), 0.0)  # a failed point: no update
    # Dropped points get weight zero (log -inf) for good; the padding's copies write the
    # same values twice.
    flat = jnp.full((n_ep * g,), -jnp.inf, carry.log_weights.dtype)
    flat = flat.at[idx].set(carry.log_weights.reshape(-1)[idx] + ll)
    log_w = flat.reshape(n_ep, g)
    log_w = log_w - jax.nn.logsumexp(log_w, axis=1, keepdims=True)
    layout = sol.layout
    shifted = jax.vmap(lambda z: shift_warm_start(z, game.horizon, game.control_dims, layout))(
        sol.mcp.z
    )
    warm = jnp.where(sol.converged[:, None], shifted, warm_all[idx])
    return log_w, warm_all.at[idx].set(warm).reshape(carry.grid_warm.shape)
