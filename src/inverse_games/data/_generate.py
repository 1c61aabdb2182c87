"""Generating interaction datasets: chunked, resumable, reproducible."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from .. import __version__
from .._parallel import require_ray
from .._progress import progress_bar
from ..scenarios import AbstractScenario
from ._format import (
    FORMAT,
    MANIFEST,
    VERSION,
    DatasetError,
    read_manifest,
    sha256,
    shard_name,
    write_manifest,
)
from ._frames import FrameConfig, add_frames, require_renderer
from ._scenario import same_scenario, scenario_config
from ._shards import _remove_stale_temporaries
from ._workers import generate_chunks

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


# Default chunking. Lockstep batches are cheaper per episode when wider (every step waits
# for its slowest solve, and each step's dispatch is paid once per batch: measured 517
# episode steps/s with 350 episodes in flight, 407 with 100, one process), but a chunk is
# also the unit of work an interruption can lose. The default depends on the episode count
# only, so that the files do not depend on the machine or on `workers` (XLA's batched
# arithmetic differs in the last bits between batch widths; see `default_chunk`).
MAX_CHUNK = 200
MIN_CHUNKS = 4


def default_chunk(episodes: int) -> int:
    """Episodes per chunk by default: balanced chunks of at most `MAX_CHUNK` episodes and
    at most a quarter of the episodes, rounded up (`MIN_CHUNKS` chunks when that fits:
    two per worker on a 2-core machine): 700 episodes -> 4 x 175, 1000 -> 5 x 200,
    100 -> 4 x 25, 6 -> 3 x 2."""
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    n_chunks = max(-(-episodes // MAX_CHUNK), min(MIN_CHUNKS, episodes))
    return -(-episodes // n_chunks)


def generate_dataset(
    scenario: AbstractScenario,
    out: str | Path,
    *,
    episodes: int,
    seed: int = 0,
    chunk: int | None = None,
    observation_noise: float | None = None,
    val_fraction: float = 0.2,
    window: int | None = None,
    stride: int = 1,
    steps: int | None = None,
    progress: bool = True,
    workers: int = 1,
    ray_address: str | None = None,
    frames: FrameConfig | None = None,
) -> Path:
    """Simulate `episodes` ground-truth episodes and write a dataset folder.

    Episodes are simulated `chunk` at a time in lockstep and each chunk is written as one
    shard (to a temporary name, then renamed) and recorded in the manifest as soon as it
    is written, so an interruption loses only the chunks in flight (at most one per
    worker): calling again with the same settings resumes where it stopped (finished
    shards are verified by checksum and kept; half-written temporaries are removed). The
    same seed and settings give the same files bit for bit, whatever `workers`.

    Args:
        scenario: what to simulate (its numbers go into the manifest).
        out: the dataset folder.
        episodes, seed: how many episodes and the seed.
        chunk: episodes per shard, simulated in lockstep; default `default_chunk`:
            balanced chunks of at most `MAX_CHUNK` = 200 episodes and at most a quarter
            of the dataset, rounded up (700 episodes -> 4 x 175, about 45 s of work each
            with 2 workers on 2 cores), so an interruption loses at most the chunks in
            flight, one per worker: at most `workers x 200` episodes. A folder being
            resumed keeps the chunking it was started with when `chunk` is not given.
            Wider lockstep batches amortise each step's stragglers (measured: 517
            episode steps/s with 350 episodes in flight, 407 with 100); smaller ones lose
            less to an interruption and keep every worker busy. Episodes' samples depend
            on their index only; their trajectories agree across chunk sizes to rounding
            (about 1e-14: XLA's batched arithmetic), bit for bit for the same chunk size.
        observation_noise: std of Gaussian noise added to the windows' observations
            (their units); default the scenario's `sensor_noise` (0 if it has none).
        val_fraction: fraction of episodes (not windows) held out for validation.
        window, stride: window length (default the game horizon) and offset.
        steps: steps per episode (default `scenario.episode_steps`).
        progress: show a progress bar with an ETA.
        workers: chunks simulated at once, each in its own process (started with
            `spawn`; the scenario is sent to it, so it must be picklable). One XLA:CPU
            process keeps about 1.4 of 2 cores busy on these small batched solves; two
            processes of 175 episodes each ran 350 episodes in 58 s where one process took
            75 s. The files do not depend on it. `inverse-games generate` uses one per CPU.
            The manifest is written by this process only. On Ctrl-C (`KeyboardInterrupt`)
            the worker processes are terminated at once (they ignore SIGINT themselves)
            and every shard already written stays recorded. A script that calls this with
            `workers > 1` needs the usual `if __name__ == "__main__":` guard (spawned
            processes import it again).
        ray_address: simulate the chunks as Ray tasks instead (the `ray` extra; see
            `inverse_games._parallel`): `"local"` starts a Ray on this machine with
            `workers` CPUs, `"auto"` or `"ray://host:port"` join a cluster, and a Ray
            this process initialised already is used as it is. The tasks return the
            chunks' arrays and this process writes every shard, so the workers need not
            see `out`; the files are the same bit for bit (on CPU workers, as Ray's are).
            On Ctrl-C the running tasks are cancelled and every shard already written
            stays recorded.
        frames: also render a camera frame of every state (`add_frames`, with `workers`
            processes; resumable and repaired the same way), for multi-modal models.
    """
    observation_noise = _check_settings(
        scenario, episodes, chunk, workers, ray_address, frames, val_fraction, observation_noise,
        stride,
    )  # fmt: skip
    window = scenario.horizon if window is None else int(window)
    steps = scenario.episode_steps if steps is None else int(steps)
    if steps < window:
        raise ValueError(f"steps ({steps}) must be at least the window ({window})")
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise DatasetError(f"{out}: exists and is not a folder; choose another folder")
    old = read_manifest(out) if (out / MANIFEST).exists() else None
    if chunk is None:
        stored = old.get("chunk") if old is not None else None
        resumable = isinstance(stored, int) and not isinstance(stored, bool) and stored >= 1
        chunk = stored if resumable else default_chunk(episodes)
    rng = np.random.default_rng([seed, 0])
    n_val = int(round(val_fraction * episodes))
    settings = {
        "scenario": scenario_config(scenario),
        "seed": int(seed),
        "episodes": int(episodes),
        "steps": steps,
        "window": window,
        "stride": int(stride),
        "chunk": int(chunk),
        "observation_noise": float(observation_noise),
        "val_episodes": sorted(int(e) for e in rng.permutation(episodes)[:n_val]),
    }
    manifest = _manifest(out, settings, old)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise DatasetError(f"{out}: cannot create the dataset folder ({err})") from None
    _remove_stale_temporaries(out)
    write_manifest(out, manifest)
    done = {s["file"] for s in manifest["shards"]}
    chunks = [(i, a, min(a + chunk, episodes)) for i, a in enumerate(range(0, episodes, chunk))]
    todo = [c for c in chunks if shard_name(c[0]) not in done]
    bar = progress_bar(
        len(todo) * steps, f"{scenario.name}: {episodes} episodes", enabled=progress, smoothing=0.1
    )
    t0 = time.perf_counter()

    def record(entry):
        manifest["shards"].append(entry)
        manifest["shards"].sort(key=lambda s: s["episodes"][0])
        write_manifest(out, manifest)

    try:
        generate_chunks(
            scenario, settings, out, todo, workers=workers, address=ray_address, bar=bar,
            record=record,
        )  # fmt: skip
    finally:
        if bar:
            bar.close()
    manifest["complete"] = True
    write_manifest(out, manifest)
    if progress and todo:
        print(f"{out}: {episodes} episodes in {time.perf_counter() - t0:.1f} s")
    if frames is not None:
        add_frames(out, frames, workers=workers, progress=progress)
    return out


def _check_settings(
    scenario, episodes, chunk, workers, ray_address, frames, val_fraction, noise, stride
) -> float:
    """`generate_dataset`'s arguments checked before anything is written; the observation
    noise (the scenario's `sensor_noise` when `None`)."""
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    if chunk is not None and chunk < 1:
        raise ValueError(f"chunk must be >= 1, got {chunk}")
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    if ray_address is not None:
        require_ray()  # before anything is written
    if frames is not None:
        require_renderer(scenario)  # not after the simulation, when the frames start
    if not 0 <= val_fraction < 1:
        raise ValueError(f"val_fraction must lie in [0, 1), got {val_fraction}")
    noise = float(getattr(scenario, "sensor_noise", 0.0)) if noise is None else noise
    if not noise >= 0:
        raise ValueError(f"observation_noise must be >= 0, got {noise}")
    if stride < 1:
        raise ValueError(f"stride must be >= 1, got {stride}")
    return noise


def _manifest(out: Path, settings: dict, old: dict | None) -> dict:
    """The manifest to write: `settings` and no shards for a new folder; for one being
    resumed (`old`, which must have the same settings), its shards whose checksums still
    hold, and its frames and features."""
    manifest = {
        "format": FORMAT,
        "version": VERSION,
        **settings,
        "shards": [],
        "complete": False,
        "library_version": __version__,
        "extra_window_arrays": [],
    }
    if old is None:
        return manifest
    diff = [
        k
        for k in _SETTINGS
        if not (
            same_scenario(old.get(k), settings[k]) if k == "scenario" else old.get(k) == settings[k]
        )
    ]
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
    for side in ("frames", "features"):  # they depend on the states only: still valid
        if old.get(side):
            manifest[side] = old[side]
    return manifest
