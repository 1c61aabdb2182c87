"""Solver benchmark on the paper's intersection game; writes bench/results/solver.json.

Figures (all float64, medians after JIT warm-up):
- cold_solve_ms_median: one solve from the default initial guess (zero controls).
- solve_ms_median: one warm-started receding-horizon solve: the previous solution shifted
  by one step (`GameSolution.shifted()`), from the state reached by applying its first
  controls.
- batch_games_per_s: 1024 games (random initial states and goals) in one call of the
  work-queue batch solver `solve_games` (default slots); `batch_vmap_games_per_s`: the
  same batch through a plain `jax.vmap(solve_game)`.
- vjp_over_solve: time of one reverse-mode pass (gradient of a function of the equilibrium
  with respect to the opponent goal, minus the forward solve) divided by one solve.
- converged_fraction: fraction of 1000 random instances with residual <= 1e-6.
- nashopt: the same game solved with nashopt (PyPI) side by side.
- wide_converged_fraction: {"intersection": x, "highway": y}, fraction of 1000 cold
  instances each drawn wide (bench/_wide.py: cars anywhere on their drivable area,
  goals anywhere in the goal box; highway gaps down to the minimum and closing speeds up
  to the speed limit) with residual <= 1e-6; wide_iterations_p99 likewise per game.
- mcplib_solved_fraction: (problem, start) pairs of the MCPLIB suite solved
  (bench/mcplib.py, which writes the per-pair table).

Random instances: opponent goals from the paper's prior (clamped to the goal box); half
of the initial states are the paper's episode starts (ego y uniform in its range, both
cars at rest), half are mid-approach states (both cars anywhere on their approach lanes,
speeds uniform in [0, max_speed]).

`--smoke` (tests/test_bench_smoke.py): one single solve, batches of 4, no VJP and no vmap
comparison (None), the first MCPLIB problem; figures meaningless.

Usage: python bench/solver.py [--no-peer] [--out DIR] [--smoke]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from inverse_games.games import solve_game, solve_games  # noqa: E402
from inverse_games.scenarios import Highway, Intersection  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _bench import add_common_arguments, machine, start, write_json  # noqa: E402,F401


def sample_goals(config: Intersection, key, n: int) -> jax.Array:
    prior = config.goal_prior
    k1, k2 = jax.random.split(key)
    comp = jax.random.bernoulli(k1, prior.weights[1], (n,)).astype(int)
    means, stds = jnp.asarray(prior.means), jnp.asarray(prior.stds)
    goals = means[comp] + stds[comp] * jax.random.normal(k2, (n, 2))
    (x0, y0), (x1, y1) = config.goal_box
    return jnp.clip(goals, jnp.array([x0, y0]), jnp.array([x1, y1]))


def sample_states(config: Intersection, key, n: int) -> jax.Array:
    k1, k2, k3, k4, k5 = jax.random.split(key, 5)
    lo, hi = config.ego_start_range
    start = jax.vmap(config.initial_state)(jax.random.uniform(k1, (n,), minval=lo, maxval=hi))
    lw, r, vmax = config.lane_width, config.vehicle_radius, config.max_speed
    ego_y = jax.random.uniform(k2, (n,), minval=lo, maxval=-0.6 * lw)
    opp_y = jax.random.uniform(k3, (n,), minval=0.45 * lw, maxval=config.lane_length / 2.5)
    v_e = jax.random.uniform(k4, (n,), maxval=vmax)
    v_o = jax.random.uniform(k5, (n,), maxval=vmax)
    approach = jnp.stack(
        [
            jnp.full(n, lw / 4),
            ego_y,
            v_e,
            jnp.full(n, np.pi / 2),
            jnp.full(n, -r),
            opp_y,
            v_o,
            jnp.full(n, -np.pi / 2),
        ],
        axis=1,
    )
    half = jnp.arange(n) % 2 == 0
    return jnp.where(half[:, None], start, approach)


def timed(fn, *args, repeats: int) -> tuple[float, object]:
    out = fn(*args)
    jax.block_until_ready(out)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn(*args)
        jax.block_until_ready(out)
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--no-peer", action="store_true", help="skip the nashopt comparison")
    add_common_arguments(parser)
    args = parser.parse_args()
    start(args)
    # One batch shape in the smoke setting: every batched solve reuses one compilation.
    n_single, n_batch, n_conv = (1, 4, 4) if args.smoke else (40, 1024, 1000)

    config = Intersection()
    game = config.game()
    key = jax.random.PRNGKey(0)
    k_state, k_goal, k_bs, k_bg = jax.random.split(key, 4)
    states = sample_states(config, k_state, max(n_single, n_conv))
    goals = sample_goals(config, k_goal, max(n_single, n_conv))

    def solve(x0, goal):
        return solve_game(game, x0, config.params(goal))

    def solve_warm(x0, goal, warm):
        return solve_game(game, x0, config.params(goal), warm_start=warm)

    cold = jax.jit(solve)
    warm = jax.jit(solve_warm)
    t0 = time.perf_counter()
    jax.block_until_ready(cold(states[0], goals[0]))
    compile_s = time.perf_counter() - t0

    cold_ms, warm_ms, warm_iters, cold_iters = [], [], [], []
    for i in range(n_single):
        t, sol = timed(cold, states[i], goals[i], repeats=3)
        cold_ms.append(1e3 * t)
        cold_iters.append(int(sol.iterations))
        x1 = jnp.concatenate([s[1] for s in sol.states])  # state after the first controls
        t, sol1 = timed(warm, x1, goals[i], sol.shifted(), repeats=3)
        warm_ms.append(1e3 * t)
        warm_iters.append(int(sol1.iterations))

    # Reverse mode through the solver.
    def loss(goal, x0):
        sol = solve(x0, goal)
        return jnp.sum(sol.states[1][:, :2] ** 2) + jnp.sum(sol.states[0][:, 1])

    grad = jax.jit(jax.grad(loss))
    fwd = jax.jit(loss)
    ratios = []  # the smoke setting skips the two costliest compilations (None)
    for i in range(0 if args.smoke else min(n_single, 20)):
        t_f, _ = timed(fwd, goals[i], states[i], repeats=3)
        t_g, _ = timed(grad, goals[i], states[i], repeats=3)
        ratios.append(max(t_g - t_f, 0.0) / t_f)

    # Batched solves: the work queue, and a plain vmap for comparison.
    def queue(x0s, gs):
        return solve_games(game, x0s, jax.vmap(config.params)(gs))

    vmapped = jax.jit(jax.vmap(solve))
    bs = sample_states(config, k_bs, n_batch)
    bg = sample_goals(config, k_bg, n_batch)
    repeats = 1 if args.smoke else 3
    t_batch, bsol = timed(queue, bs, bg, repeats=repeats)
    t_vmap = None if args.smoke else timed(vmapped, bs, bg, repeats=1)[0]

    # Convergence over random instances.
    csol = queue(states[:n_conv], goals[:n_conv])
    ok = np.asarray(csol.converged) & (np.asarray(csol.residual) <= 1e-6)
    iters = np.asarray(csol.iterations)
    failures = np.nonzero(~ok)[0].tolist()

    # Wide distributions (cold solves, work queue, default solver).
    from _wide import highway_instances, intersection_instances
    from mcplib import run as run_mcplib

    n_wide = 4 if args.smoke else 1000
    hw = Highway()
    hgame = hw.game()
    wx, wg = intersection_instances(config, jax.random.PRNGKey(11), n_wide)
    hx, hs = highway_instances(hw, jax.random.PRNGKey(12), n_wide)
    t0 = time.perf_counter()
    wsol = queue(wx, wg)
    jax.block_until_ready(wsol)
    wide_s = time.perf_counter() - t0
    hsol = solve_games(hgame, hx, hs)
    wide, wide_p99, wide_failed = {}, {}, {}
    for name, sol in (("intersection", wsol), ("highway", hsol)):
        good = np.asarray(sol.converged) & (np.asarray(sol.residual) <= 1e-6)
        wide[name] = float(good.mean())
        wide_p99[name] = float(np.percentile(np.asarray(sol.iterations), 99))
        wide_failed[name] = np.nonzero(~good)[0].tolist()[:20]
    rows = run_mcplib(args.smoke)
    mcplib_solved = [r for r in rows if r["converged"]]

    results = {
        "machine": machine(),
        "game": "intersection (2 bicycles, T=15, 60 controls, 105 inequality rows)",
        "compile_s": compile_s,
        "cold_solve_ms_median": statistics.median(cold_ms),
        "cold_iterations_median": statistics.median(cold_iters),
        "solve_ms_median": statistics.median(warm_ms),
        "warm_iterations_median": statistics.median(warm_iters),
        "batch_size": n_batch,
        "batch_s": t_batch,
        "batch_games_per_s": n_batch / t_batch,
        "batch_converged_fraction": float(np.mean(np.asarray(bsol.converged))),
        "batch_vmap_games_per_s": None if t_vmap is None else n_batch / t_vmap,
        "vjp_over_solve": statistics.median(ratios) if ratios else None,
        "converged_fraction": float(ok.mean()),
        "converged_instances": int(ok.size),
        "iterations_percentiles_50_90_99_max": [
            float(np.percentile(iters, q)) for q in (50, 90, 99, 100)
        ],
        "failed_instances": failures[:20],
        "wide_instances": n_wide,
        "wide_converged_fraction": wide,
        "wide_iterations_p99": wide_p99,
        "wide_failed_instances": wide_failed,
        "wide_intersection_batch_s": wide_s,
        "mcplib_solved_fraction": len(mcplib_solved) / len(rows),
        "mcplib_failed": [
            f"{r['problem']}/{r['start']}: {r['known_failure'] or r['result']}"
            for r in rows
            if not r["converged"]
        ],
    }
    if not args.no_peer:
        from _nashopt_peer import box_only, compare

        # The full game (105 inequality rows) and the box-bounds-only variant of peers.md.
        results["nashopt"] = {
            "full_game": compare(config, game, states[0], goals[0], max_nfev=50),
            "box_bounds_only": compare(config, box_only(game), states[0], goals[0]),
        }

    for k, v in results.items():
        print(f"{k}: {v}")
    write_json(args.out / "solver.json", results, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
