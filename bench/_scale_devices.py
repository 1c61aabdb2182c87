"""One side of bench/scale.py's device comparison, in a fresh process (the CPU device
count is fixed when JAX starts; `$INVERSE_GAMES_CPU_DEVICES` sets it).

Measures, with every device of this process: `batch_games_per_s` (1024 intersection games
in one `solve_games` call, cold starts, one work queue per device),
`simulate_episode_steps_per_s` (64 intersection episodes for 30 closed-loop steps in
lockstep, the episode fit's replays) and `train_step_ms`
(one ELBO training step of 128 windows of DATASET, the paper's model sizes: 128 x 2
components x 2 segments = 512 solves). Medians after a warm-up. Prints one JSON line.

`--smoke`: 4 games, 4 episodes x 3 steps, a training step of 4 windows.

Usage: python bench/_scale_devices.py DATASET [--smoke]
"""

from __future__ import annotations

import json
import statistics
import sys
import time
from pathlib import Path

import inverse_games

inverse_games.use_all_cores()

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from inverse_games.data import load_dataset  # noqa: E402
from inverse_games.games import solve_games  # noqa: E402
from inverse_games.inference import TrainConfig, VAEConfig, observation_model  # noqa: E402
from inverse_games.scenarios import Intersection  # noqa: E402
from inverse_games.simulation import simulate  # noqa: E402

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from _private import (  # noqa: E402
    _batch,
    _setup,
    _train_step,
    build_optimizer,
    fresh_state,
    training_devices,
)


def median_s(fn, repeats: int) -> float:
    jax.block_until_ready(fn())
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    from solver import sample_goals, sample_states

    smoke = "--smoke" in sys.argv[2:]
    n, episodes, steps, size = (4, 4, 3, 4) if smoke else (1024, 64, 30, 128)
    devices = training_devices(None)
    out = {"devices": len(jax.devices())}
    config = Intersection()
    game = config.game()
    x0 = sample_states(config, jax.random.PRNGKey(1), n)
    params = jax.vmap(config.params)(sample_goals(config, jax.random.PRNGKey(2), n))
    solve = jax.jit(lambda x, p: solve_games(game, x, p, devices=devices).mcp.z)
    out["batch_games_per_s"] = n / median_s(lambda: solve(x0, params), 3)

    # Closed-loop replays as the episode fit runs them: 64 episodes in lockstep, 30 steps.
    keys = jax.random.split(jax.random.PRNGKey(3), episodes)
    ex0, eparams = config.sample_episodes(keys)
    sim_s = median_s(lambda: simulate(config, ex0, eparams, steps=steps, devices=devices).states, 1)
    out["simulate_episode_steps_per_s"] = episodes * steps / sim_s

    model_config = VAEConfig()
    train_config = TrainConfig(method="elbo", batch_size=size)
    setup = _setup(load_dataset(sys.argv[1]), model_config, train_config)
    model, opt_state, cache, _ = fresh_state(setup)
    obs = observation_model(setup.scenario, model_config, train_config, devices)
    optimizer = build_optimizer(train_config.clip_value)
    idx = np.arange(min(size, len(setup.train_windows)))
    batch, _ = _batch(setup.train_windows, setup.train_anchors, idx, np.asarray(cache), size)
    f64 = jnp.float64

    def step():
        return _train_step(
            model, opt_state, batch, jax.random.PRNGKey(0), jnp.asarray(1e-3, f64), obs,
            optimizer, jnp.asarray(1.0, f64), jnp.asarray(0.1, f64), jnp.asarray(1.0, f64), (),
        )[2]  # fmt: skip

    out["train_step_ms"] = 1e3 * median_s(step, 5)
    out["train_step_loss"] = float(step())
    print(json.dumps(out))


if __name__ == "__main__":
    main()
