"""One shard of a dataset: simulate a chunk of episodes, cut its windows, write it."""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from ..scenarios import flat_params
from ..simulation import simulate
from ._format import MANIFEST, shard_name, write_shard
from ._windows import extract_windows


def episode_keys(seed: int, start: int, stop: int) -> jax.Array:
    """Per-episode PRNG keys: episode `e` always gets the same key, whatever the chunking."""
    base = jax.random.PRNGKey(seed)
    return jax.vmap(lambda e: jax.random.fold_in(base, e))(jnp.arange(start, stop))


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
        "params": np.asarray(flat_params(params)),
        "failures": np.asarray(batch.failures),
        "truth": truth,
        "window_episode": np.concatenate(w_ep),
        "window_start": np.concatenate(w_start),
        "initial_states": np.concatenate(w_init),
        "observations": np.concatenate(w_obs),
        "window_truth": np.concatenate(w_truth),
    }


# Temporary files of interrupted writes (`atomic_path` names them `.<stem>.tmp-*`).
_STALE = (".shard-*.tmp-*", f".{Path(MANIFEST).stem}.tmp-*")


def _remove_stale_temporaries(out: Path) -> None:
    """Remove half-written shards and manifests left by a killed run (they are never read:
    only files named in the manifest are)."""
    for pattern in _STALE:
        for path in out.glob(pattern):
            try:
                path.unlink()
            except FileNotFoundError:
                pass


def _write_chunk(out: Path, index, start, stop, arrays: dict[str, np.ndarray]) -> dict:
    """Write a simulated chunk as shard `index` atomically, return its manifest entry."""
    digest = write_shard(out / shard_name(index), arrays)
    return {
        "file": shard_name(index),
        "episodes": [start, stop],
        "windows": int(len(arrays["observations"])),
        "sha256": digest,
        "solve_failures": int(arrays["failures"].sum()),
    }
