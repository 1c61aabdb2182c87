"""bench/vae.py's steps: the dataset and the run it measures (made if missing), the
plateau rule on a run's validation loss, and the timings of posterior sampling and of
one ELBO training step."""

from __future__ import annotations

import json
import subprocess
import time
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from _private import (
    _batch,
    _setup,
    _train_step,
    build_optimizer,
    learning_rate,
    load_state,
)

from inverse_games.data import DatasetError, generate_dataset, load_dataset
from inverse_games.inference import observation_model
from inverse_games.scenarios import Intersection

HERE = Path(__file__).resolve().parent
CONFIG = HERE / "configs" / "vae_intersection.toml"
NOISE = 0.01  # the dataset's sensor noise (scenario units): its likelihood's too


def ensure_dataset(folder: Path, episodes: int = 700, workers: int = 2) -> None:
    """The dataset in `folder`, generated or, if interrupted, finished."""
    try:
        load_dataset(folder)
        return
    except DatasetError:  # missing or interrupted: generate_dataset resumes
        pass
    print(f"generating the {episodes}-episode dataset in {folder}")
    generate_dataset(
        Intersection(), folder, episodes=episodes, seed=0, workers=workers, observation_noise=NOISE
    )


def ensure_run(data: Path, run: Path, method: str) -> dict:
    """Train with the command (whole process timed) unless the run is already there."""
    timing = run / "bench_timing.json"
    if timing.is_file():
        return json.loads(timing.read_text())
    cmd = ["inverse-games", "train", "--data", str(data), "--out", str(run), "--quiet"]
    if method == "elbo":
        cmd += ["--config", str(CONFIG)]
    print("running", " ".join(cmd))
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True)
    out = {"process_s": time.perf_counter() - t0}
    timing.write_text(json.dumps(out))
    return out


def plateau(history: list[dict], process_s: float) -> dict:
    """The issue's plateau rule on the validation loss."""
    val = np.array([h["val_loss"] for h in history])
    wall = np.array([h["wall_s"] for h in history])
    best = np.minimum.accumulate(val)
    gap = val[0] - best[-1]
    reached = int(np.nonzero(val <= best[-1] + 0.01 * gap)[0][0])
    tail = max(1, int(np.ceil(0.2 * len(val))))
    before = best[-tail - 1]
    improvement = (before - best[-1]) / abs(before)
    overhead = process_s - wall[-1]  # start-up, data loading, final plots
    return {
        "epoch": reached + 1,
        "epochs_run": len(val),
        "minutes": (overhead + wall[reached]) / 60,
        "first_val_loss": float(val[0]),
        "best_val_loss": float(best[-1]),
        "last_20pct_improvement": float(improvement),
        "plateau_check": bool(improvement < 0.005),
        "process_overhead_s": float(overhead),
    }


def time_posterior(model, y, calls: int = 200) -> float:
    sample = eqx.filter_jit(lambda m, y, k: m.sample_posterior(y, 1000, key=k))
    key = jax.random.PRNGKey(0)
    sample(model, y, key).block_until_ready()
    times = []
    for i in range(calls):
        k = jax.random.fold_in(key, i)
        t0 = time.perf_counter()
        sample(model, y, k).block_until_ready()
        times.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(times))


def time_train_steps(run_dir: Path, run, dataset) -> dict:
    """Steps from the finished run's state, with its warm-start cache and from zeros."""
    setup = _setup(dataset, run.model_config, run.train_config)
    spe = len(setup.train_windows) // run.train_config.batch_size
    optimizer = build_optimizer(run.train_config.clip_value)
    dtype = jnp.result_type(float)
    model, opt_state, cache, _ = load_state(run_dir, run.info, setup)
    cache = np.asarray(cache)
    obs_model = observation_model(setup.scenario, run.model_config, run.train_config)
    rng = np.random.default_rng(0)
    lr = jnp.asarray(learning_rate(run.train_config, spe, run.train_config.epochs * spe), dtype)
    out = {}
    for name, c in (("warm", cache), ("cold", np.zeros_like(cache))):
        times, iters, fails = [], [], []
        for rep in range(16):
            idx = rng.permutation(len(setup.train_windows))[: run.train_config.batch_size]
            size = run.train_config.batch_size
            batch, _ = _batch(setup.train_windows, setup.train_anchors, idx, c, size)
            t0 = time.perf_counter()
            _, _, loss, terms = _train_step(
                model,
                opt_state,
                batch,
                jax.random.PRNGKey(rep),
                lr,
                obs_model,
                optimizer,
                1.0,
                0.05,
            )
            loss.block_until_ready()
            if rep:  # the first one compiles
                times.append(time.perf_counter() - t0)
                iters.append(float(np.mean(terms.iterations)))
                fails.append(float(np.mean(~np.asarray(terms.converged))))
        out[name] = {
            "ms": 1e3 * float(np.median(times)),
            "iterations_mean": float(np.mean(iters)),
            "failed_fraction": float(np.mean(fails)),
        }
    return out
