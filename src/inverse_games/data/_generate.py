"""Generating interaction datasets: chunked, resumable, reproducible."""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from .. import __version__
from ..scenarios import SCENARIOS, AbstractScenario
from ..simulation import simulate
from ._format import (
    FORMAT,
    VERSION,
    DatasetError,
    read_manifest,
    sha256,
    shard_name,
    write_manifest,
    write_shard,
)
from ._windows import extract_windows

# Settings that define a dataset: a resumed run must match all of them.
_SETTINGS = (
    "scenario",
    "seed",
    "episodes",
    "steps",
    "window",
    "stride",
    "chunk",
    "observation_noise",
    "val_episodes",
)


def scenario_config(scenario: AbstractScenario) -> dict:
    """Name and numeric fields of a scenario (JSON-serialisable)."""
    fields = {
        f.name: getattr(scenario, f.name)
        for f in dataclasses.fields(scenario)
        if isinstance(getattr(scenario, f.name), int | float | str | bool)
    }
    return {"name": scenario.name, "config": fields}


def scenario_from_config(entry: dict) -> AbstractScenario:
    name = entry.get("name")
    if name not in SCENARIOS:
        raise DatasetError(f"unknown scenario {name!r} (known: {sorted(SCENARIOS)})")
    try:
        return SCENARIOS[name](**entry.get("config", {}))
    except TypeError as err:
        raise DatasetError(f"scenario {name!r}: bad configuration ({err})") from None


def episode_keys(seed: int, start: int, stop: int) -> jax.Array:
    """Per-episode PRNG keys: episode `e` always gets the same key, whatever the chunking."""
    base = jax.random.PRNGKey(seed)
    return jax.vmap(lambda e: jax.random.fold_in(base, e))(jnp.arange(start, stop))


def _flat_params(params) -> np.ndarray:
    leaves = jax.tree_util.tree_leaves(params)
    return np.concatenate([np.asarray(p).reshape(len(p), -1) for p in leaves], axis=1)


def simulate_chunk(scenario, settings, start, stop, progress=None) -> dict[str, np.ndarray]:
    """Simulate episodes `[start, stop)` and cut their windows.

    A short last chunk is padded with the following episode indices (simulated, then
    dropped) so that every chunk has the same batch shape: one compilation per run, and
    identical arithmetic for every chunk.
    """
    n = stop - start
    pad_stop = start + settings["chunk"]
    x0, params = scenario.sample_episodes(episode_keys(settings["seed"], start, pad_stop))
    batch = simulate(scenario, x0, params, steps=settings["steps"], progress=progress)
    batch, params = jax.tree_util.tree_map(lambda a: a[:n], (batch, params))
    states = np.asarray(batch.states)
    truth = np.asarray(jax.vmap(scenario.truth)(params))
    obs_all = np.asarray(jax.vmap(scenario.observe)(batch.states))
    w_ep, w_start, w_init, w_obs, w_truth = [], [], [], [], []
    for i, e in enumerate(range(start, stop)):
        starts, init, observed = extract_windows(
            states[i], obs_all[i], settings["window"], settings["stride"]
        )
        if settings["observation_noise"] > 0:
            # numpy generator seeded by (seed, episode): reproducible, chunking-independent.
            rng = np.random.default_rng([settings["seed"], e, 1])
            observed = observed + settings["observation_noise"] * rng.standard_normal(
                observed.shape
            )
        w_ep.append(np.full(len(starts), e))
        w_start.append(starts)
        w_init.append(init)
        w_obs.append(observed)
        w_truth.append(np.repeat(truth[i][None], len(starts), axis=0))
    return {
        "episode": np.arange(start, stop),
        "states": states,
        "controls": np.asarray(batch.controls),
        "params": _flat_params(params),
        "failures": np.asarray(batch.failures),
        "truth": truth,
        "window_episode": np.concatenate(w_ep),
        "window_start": np.concatenate(w_start),
        "initial_states": np.concatenate(w_init),
        "observations": np.concatenate(w_obs),
        "window_truth": np.concatenate(w_truth),
    }


MAX_CHUNK = 400


def generate_dataset(
    scenario: AbstractScenario,
    out: str | Path,
    *,
    episodes: int,
    seed: int = 0,
    chunk: int | None = None,
    observation_noise: float = 0.0,
    val_fraction: float = 0.2,
    window: int | None = None,
    stride: int = 1,
    steps: int | None = None,
    progress: bool = True,
    workers: int = 1,
) -> Path:
    """Simulate `episodes` ground-truth episodes and write a dataset folder.

    Episodes are simulated `chunk` at a time in lockstep and each chunk is written as one
    shard, so an interrupted run loses at most the chunk in flight: calling again with the
    same settings resumes where it stopped (finished shards are verified by checksum and
    kept). The same seed and settings give the same files bit for bit.

    Args:
        scenario: what to simulate (its numbers go into the manifest).
        out: the dataset folder.
        episodes, seed: how many episodes and the seed.
        chunk: episodes per shard, simulated in lockstep; default: balanced chunks of at
            most `MAX_CHUNK` (700 episodes -> 2 x 350). Wider lockstep batches amortise
            each step's stragglers (measured: 517 episode steps/s with 350 episodes in
            flight, 407 with 100); smaller ones lose less to an interruption.
        observation_noise: std of Gaussian noise added to the windows' observations.
        val_fraction: fraction of episodes (not windows) held out for validation.
        window, stride: window length (default the game horizon) and offset.
        steps: steps per episode (default `scenario.episode_steps`).
        progress: show a progress bar with an ETA.
        workers: chunks simulated at once, each in its own process (started with
            `spawn`; the scenario is sent to it, so it must be picklable). One XLA:CPU
            process keeps about 1.4 of 2 cores busy on these small batched solves; two
            processes of 175 episodes each ran 350 episodes in 58 s where one process took
            75 s. The files do not depend on it. `inverse-games generate` uses one per CPU.
            A script that calls this with `workers > 1` needs the usual
            `if __name__ == "__main__":` guard (spawned processes import it again).
    """
    if chunk is None:
        chunk = -(-episodes // -(-episodes // MAX_CHUNK)) if episodes > 0 else 1
    if episodes < 1 or chunk < 1:
        raise ValueError(f"episodes and chunk must be >= 1, got {episodes}, {chunk}")
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    if not 0 <= val_fraction < 1:
        raise ValueError(f"val_fraction must lie in [0, 1), got {val_fraction}")
    if not observation_noise >= 0:
        raise ValueError(f"observation_noise must be >= 0, got {observation_noise}")
    window = scenario.horizon if window is None else int(window)
    steps = scenario.episode_steps if steps is None else int(steps)
    if steps < window:
        raise ValueError(f"steps ({steps}) must be at least the window ({window})")
    out = Path(out)
    rng = np.random.default_rng([seed, 0])
    n_val = int(round(val_fraction * episodes))
    val = sorted(int(e) for e in rng.permutation(episodes)[:n_val])
    settings = {
        "scenario": scenario_config(scenario),
        "seed": int(seed),
        "episodes": int(episodes),
        "steps": steps,
        "window": window,
        "stride": int(stride),
        "chunk": int(chunk),
        "observation_noise": float(observation_noise),
        "val_episodes": val,
    }
    manifest = {
        "format": FORMAT,
        "version": VERSION,
        **settings,
        "shards": [],
        "complete": False,
        "library_version": __version__,
        "extra_window_arrays": [],
    }
    if (out / "manifest.json").exists():
        old = read_manifest(out)
        diff = [k for k in _SETTINGS if old.get(k) != settings[k]]
        if diff:
            raise DatasetError(
                f"{out}: holds a dataset with other settings ({', '.join(diff)}); choose "
                "another folder or delete it"
            )
        manifest["shards"] = [
            s
            for s in old["shards"]
            if (out / s["file"]).is_file() and sha256(out / s["file"]) == s["sha256"]
        ]
    out.mkdir(parents=True, exist_ok=True)
    write_manifest(out, manifest)
    done = {s["file"] for s in manifest["shards"]}
    chunks = [(i, a, min(a + chunk, episodes)) for i, a in enumerate(range(0, episodes, chunk))]
    todo = [c for c in chunks if shard_name(c[0]) not in done]
    bar = _progress_bar(len(todo) * steps, progress, f"{scenario.name}: {episodes} episodes")
    t0 = time.perf_counter()

    def record(entry):
        manifest["shards"].append(entry)
        manifest["shards"].sort(key=lambda s: s["episodes"][0])
        write_manifest(out, manifest)

    if workers > 1 and len(todo) > 1:
        _generate_parallel(scenario, settings, out, todo, min(workers, len(todo)), bar, record)
    else:
        for index, start, stop in todo:
            step = (lambda *_: bar.update(1)) if bar else None
            record(_simulate_shard(scenario, settings, out, index, start, stop, step))
    if bar:
        bar.close()
    manifest["complete"] = True
    write_manifest(out, manifest)
    if progress and todo:
        print(f"{out}: {episodes} episodes in {time.perf_counter() - t0:.1f} s")
    return out


def _simulate_shard(scenario, settings, out: Path, index, start, stop, progress) -> dict:
    """Simulate one chunk, write its shard atomically, return its manifest entry."""
    arrays = simulate_chunk(scenario, settings, start, stop, progress=progress)
    digest = write_shard(out / shard_name(index), arrays)
    return {
        "file": shard_name(index),
        "episodes": [start, stop],
        "windows": int(len(arrays["observations"])),
        "sha256": digest,
        "solve_failures": int(arrays["failures"].sum()),
    }


def _worker_init(x64: bool) -> None:
    # A spawned process starts with JAX's defaults; use the parent's precision.
    jax.config.update("jax_enable_x64", x64)


def _worker(scenario, settings, out, index, start, stop, queue) -> dict:
    return _simulate_shard(scenario, settings, out, index, start, stop, lambda *_: queue.put(1))


def _generate_parallel(scenario, settings, out, todo, workers, bar, record) -> None:
    """Chunks in `workers` processes; the manifest is written here as shards finish, so
    an interruption keeps every finished shard (a shard whose entry was not recorded yet
    is simulated again on resume)."""
    import concurrent.futures as cf
    import multiprocessing as mp

    ctx = mp.get_context("spawn")  # fork is unsafe once JAX has started its threads
    with ctx.Manager() as manager:
        queue = manager.Queue()
        pool = cf.ProcessPoolExecutor(
            max_workers=workers,
            mp_context=ctx,
            initializer=_worker_init,
            initargs=(bool(jax.config.jax_enable_x64),),
        )
        try:
            pending = {
                pool.submit(_worker, scenario, settings, out, index, start, stop, queue)
                for index, start, stop in todo
            }
            while pending:
                finished, pending = cf.wait(pending, timeout=0.25)
                ticks = 0
                while not queue.empty():
                    queue.get()
                    ticks += 1
                if bar and ticks:
                    bar.update(ticks)
                for future in finished:
                    record(future.result())
        finally:
            pool.shutdown(wait=True, cancel_futures=True)


def _progress_bar(total: int, enabled: bool, desc: str):
    if not enabled or total == 0:
        return None
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=desc, unit="step", smoothing=0.1)
