"""Checks on two CPU host devices, run in a fresh process by tests/test_devices.py (the
device count is fixed when JAX starts). Prints one JSON line of measured differences."""

import json
import sys
from pathlib import Path

import inverse_games

assert inverse_games.use_all_cores(2) == 2  # before any JAX computation

import equinox as eqx  # noqa: E402
import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).parent))
from _toy import ToyLine  # noqa: E402

from inverse_games.inference import (  # noqa: E402
    Batch,
    GameObservationModel,
    StructuredVAE,
    VAEConfig,  # noqa: E402
)
from inverse_games.inference.training._train_steps import _nets, _train_step, build_optimizer  # noqa: E402
from inverse_games.solver import SemismoothNewton, solve_mcp_batch  # noqa: E402

out = {"devices": len(jax.devices())}

# A dense LCP of 80 unknowns, 7 members (not a multiple of 2: padding). Batched LAPACK
# calls deadlock from about 60 unknowns on under two host devices; this must finish.
n, b = 80, 7
rng = np.random.default_rng(0)
a = rng.normal(size=(n, n))
m = jnp.asarray(a @ a.T / n + np.eye(n))
q = jnp.asarray(rng.normal(size=(b, n)))
lo, hi = jnp.zeros(n), jnp.full(n, jnp.inf)


def lcp(q, m, devices):
    return solve_mcp_batch(
        lambda z, q: m @ z + q, lower=lo, upper=hi, theta=q, z0=jnp.zeros((b, n)), devices=devices
    )


one, two = lcp(q, m, None), lcp(q, m, jax.devices())
out["lcp_z"] = float(jnp.max(jnp.abs(one.z - two.z)))
out["lcp_iterations_equal"] = bool(jnp.all(one.iterations == two.iterations))
out["lcp_converged"] = bool(jnp.all(two.converged))
out["lcp_active"] = int(jnp.sum(two.z == 0.0))


def loss(q, m, devices):
    return jnp.sum(lcp(q, m, devices).z ** 2)


g1 = jax.grad(loss, argnums=(0, 1))(q, m, None)
g2 = jax.grad(loss, argnums=(0, 1))(q, m, jax.devices())
out["lcp_grad_q"] = float(jnp.max(jnp.abs(g1[0] - g2[0])))
out["lcp_grad_m"] = float(jnp.max(jnp.abs(g1[1] - g2[1])))
out["lcp_grad_scale"] = float(jnp.max(jnp.abs(g1[1])))

# One ELBO training step of the toy line (5 windows: padded), 1 device against 2.
scenario = ToyLine()
keys = jax.random.split(jax.random.PRNGKey(5), 5)
x0, params = scenario.sample_episodes(keys)
from inverse_games.games import solve_games  # noqa: E402

sol = solve_games(scenario.game(), x0, params)
y = jax.vmap(scenario.observe)(jnp.concatenate(sol.states, axis=-1)[:, 1:]).reshape(5, -1)
y = y + 0.05 * jax.random.normal(jax.random.PRNGKey(6), y.shape)
config = VAEConfig(
    latent_dim=2, encoder_widths=(32,), decoder_widths=(32,), components=2, likelihood_noise=0.05
)
batch = Batch(y, x0[:, None], params, jnp.zeros((5, 2, 1, sol.mcp.z.shape[1])), jnp.ones(5, bool))
model = StructuredVAE(
    config, y.mean(0), y.std(0) + 0.1, scenario.hidden_box, key=jax.random.PRNGKey(1)
)
optimizer = build_optimizer(10.0)
opt_state = optimizer.init(eqx.filter(_nets(model), eqx.is_inexact_array))
steps = {}
for name, devices in (("one", None), ("two", tuple(jax.devices()))):
    om = GameObservationModel(scenario, SemismoothNewton(), devices=devices)
    steps[name] = _train_step(
        model, opt_state, batch, jax.random.PRNGKey(2), 1e-2, om, optimizer, 1.0, 0.1
    )
leaves = [jax.tree_util.tree_leaves(eqx.filter(s[0], eqx.is_inexact_array)) for s in steps.values()]
moved = [jax.tree_util.tree_leaves(eqx.filter(model, eqx.is_inexact_array)), leaves[0]]
out["train_params"] = max(float(jnp.max(jnp.abs(x - y))) for x, y in zip(*leaves, strict=True))
out["train_moved"] = max(float(jnp.max(jnp.abs(x - y))) for x, y in zip(*moved, strict=True))
out["train_loss"] = abs(float(steps["one"][2]) - float(steps["two"][2]))

# A reference posterior's grid (an observation model with devices shards every column).
from inverse_games.inference import grid_log_likelihood, grid_points  # noqa: E402

points, _ = grid_points(scenario.hidden_box, 14)
grids = [
    grid_log_likelihood(
        GameObservationModel(scenario, SemismoothNewton(), devices=d),
        jnp.full(y.shape[1], 0.05),
        y[0],
        x0[0],
        params[0],
        points,
        (14,),
        width=7,
    )  # fmt: skip
    for d in (None, tuple(jax.devices()))
]
out["grid_ll"] = float(np.max(np.abs(grids[0][0] - grids[1][0])))
out["grid_ll_spread"] = float(np.ptp(grids[0][0]))
out["grid_failed"] = grids[0][1] + grids[1][1]

# Closed-loop simulation (the episode fit's replays): every step's solves split.
from inverse_games.simulation import simulate  # noqa: E402

x0s, ps = scenario.sample_episodes(jax.random.split(jax.random.PRNGKey(7), 5))
sims = [simulate(scenario, x0s, ps, steps=6, devices=d) for d in (None, jax.devices())]
out["simulate_states"] = float(jnp.max(jnp.abs(sims[0].states - sims[1].states)))
out["simulate_moved"] = float(jnp.max(jnp.abs(sims[0].states[:, -1] - sims[0].states[:, 0])))

# A planner's step: the episodes' ordinary games split over the devices (solve_plan, as
# the belief planners call it with BeliefSettings(devices=...)).
from inverse_games.simulation import Belief, GameCarry, solve_plan  # noqa: E402

warm = jnp.zeros((5, sol.mcp.z.shape[1]))
belief = Belief(hypotheses=jnp.zeros((5, 1, 1)), weights=jnp.ones((5, 1)))
plans = [
    solve_plan(scenario, GameCarry(params=ps, warm=warm), x0s, belief, devices=d)
    for d in (None, tuple(jax.devices()))
]
out["plan_controls"] = float(jnp.max(jnp.abs(plans[0][0].controls - plans[1][0].controls)))
out["plan_ok"] = bool(jnp.all(plans[1][0].ok))

# The count is fixed once JAX has started.
try:
    inverse_games.use_all_cores(3)
    out["late_call"] = "accepted"
except RuntimeError as err:
    out["late_call"] = str(err)
print(json.dumps(out))
