"""Reference posteriors of many windows on one grid, cached on disk and resumable."""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Sequence
from pathlib import Path

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._io import atomic_path
from ..scenarios import GoalMixture
from ._elbo import GameObservationModel
from ._reference import (
    CACHE_VERSION,
    GridPosterior,
    ReferenceCacheError,
    _grid,
    grid_log_likelihood,
    log_prior_density,
)


# ---- many windows, cached ------------------------------------------------------------------
class ReferencePosteriors:
    """Reference posteriors of `N` windows on one grid (numpy arrays).

    Attributes:
        points: `(G, d)` cell centres; widths: `(d,)`; shape: cells per axis.
        log_likelihood: `(N, G)` grid log-likelihoods (`-inf` at failed solves).
        log_prior: `(G,)` log prior density at the centres.
        failed: `(N,)` failed solves per window.
    """

    def __init__(self, points, widths, shape, log_likelihood, log_prior, failed):
        self.points, self.widths, self.shape = points, widths, tuple(shape)
        self.log_likelihood, self.log_prior, self.failed = log_likelihood, log_prior, failed

    def __len__(self) -> int:
        return len(self.log_likelihood)

    @property
    def log_weights(self) -> Float[np.ndarray, "N G"]:
        """`(N, G)` log posterior cell masses (each row logsumexp 0)."""
        logp = self.log_likelihood + self.log_prior
        top = np.max(logp, axis=1, keepdims=True)
        return logp - top - np.log(np.sum(np.exp(logp - top), axis=1, keepdims=True))

    def means(self) -> Float[np.ndarray, "N d"]:
        """`(N, d)` posterior means of all windows."""
        return np.exp(self.log_weights) @ self.points

    def posterior(self, i: int) -> GridPosterior:
        """Window `i`'s `GridPosterior`."""
        return GridPosterior.from_log_likelihood(
            self.points,
            self.widths,
            self.shape,
            self.log_likelihood[i],
            self.log_prior,
            self.failed[i],
        )


def _digest(*arrays) -> str:
    h = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(np.asarray(a, dtype=np.float64))
        h.update(repr(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def _fingerprint(observation_model, obs_std, windows, box, shape) -> dict:
    from ..data import scenario_config

    solver = observation_model.solver
    fields = {f.name: getattr(solver, f.name) for f in dataclasses.fields(solver)}
    fp = {
        "version": CACHE_VERSION,
        "dtype": str(jnp.result_type(float)),
        "grid": list(shape),
        "box": [[float(v) for v in b] for b in box],
        "scenario": scenario_config(observation_model.scenario),
        "solver": {k: v for k, v in fields.items() if isinstance(v, int | float | str | None)},
        "inv_variance_sha256": _digest(observation_model.inv_variance),
        "obs_std_sha256": _digest(obs_std),
        "windows": len(windows),
        "windows_sha256": _digest(windows.observations, windows.initial_states, windows.known),
    }
    return json.loads(json.dumps(fp))  # tuples -> lists, as read back


def _load_cache(path: Path, fingerprint: dict, n: int, g: int):
    try:
        with np.load(path, allow_pickle=False) as f:
            stored = json.loads(str(f["fingerprint"]))
            ll, failed, done = f["log_likelihood"], f["failed"], int(f["done"])
    except (OSError, ValueError, KeyError) as err:
        raise ReferenceCacheError(f"{path}: unreadable reference cache ({err})") from None
    if stored != fingerprint:
        diff = sorted(
            k for k in fingerprint.keys() | stored.keys() if stored.get(k) != fingerprint.get(k)
        )
        raise ReferenceCacheError(
            f"{path}: reference cache of other settings ({', '.join(diff)} differ); delete it "
            "or pass another cache path"
        )
    if ll.shape != (n, g) or failed.shape != (n,) or not 0 <= done <= n:
        raise ReferenceCacheError(f"{path}: corrupt reference cache (shapes or count)")
    return ll, failed, done


def _save_cache(path: Path, fingerprint: dict, points, ll, failed, done: int) -> None:
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            np.savez(
                f,
                fingerprint=np.asarray(json.dumps(fingerprint, sort_keys=True)),
                points=points,
                log_likelihood=ll,
                failed=failed,
                done=np.asarray(done),
            )


def reference_posteriors(
    observation_model: GameObservationModel,
    obs_std: Float[Array, " k"],
    windows,
    mixture: GoalMixture,
    *,
    size: int | Sequence[int] = 64,
    cache: str | Path | None = None,
    save_every: int = 10,
    width: int | None = None,
    progress: bool = True,
) -> ReferencePosteriors:
    """Grid reference posteriors of every window (`grid_log_likelihood` per window).

    Args:
        observation_model, obs_std: the likelihood, as in `grid_log_likelihood`.
        windows: a `Windows` (its `observations`, `initial_states`, `known`; `N` rows).
        mixture: the true prior; the grid covers its `box` with `size` cells per axis.
        cache: an `.npz` file holding the log-likelihoods computed so far, rewritten
            atomically every `save_every` windows and when the loop stops (also by an
            exception or Ctrl-C), so a later call resumes at the first missing window and
            a finished one recomputes nothing. Its fingerprint (grid, box, scenario
            configuration, solver settings, hashes of `inv_variance`, `obs_std` and the
            windows' arrays) must match: a cache of other settings is refused with
            `ReferenceCacheError` rather than overwritten (it may hold hours of solves).
            The prior is not part of it: it only enters through `log_prior`.
        width: 1-D grids only, the batch width (`grid_log_likelihood`).
        progress: show a tqdm bar.

    Returns:
        `ReferencePosteriors`: log-likelihoods `(N, G)`, failed solves `(N,)`, the grid
        and the prior's log-density `(G,)`; `.posterior(i)` is window `i`'s posterior.
    """
    from tqdm.auto import tqdm

    points, widths, shape = _grid(mixture.box, size)
    n, g = len(windows), len(points)
    ll, failed, done = np.full((n, g), np.nan), np.zeros(n, dtype=np.int64), 0
    fingerprint = path = None
    if cache is not None:
        path = Path(cache)
        fingerprint = _fingerprint(observation_model, obs_std, windows, mixture.box, shape)
        if path.exists():
            ll, failed, done = _load_cache(path, fingerprint, n, g)
    saved = done
    bar = tqdm(total=n, initial=done, disable=not progress, desc="reference", unit="window")
    try:
        for i in range(done, n):
            ll[i], failed[i] = grid_log_likelihood(
                observation_model,
                obs_std,
                windows.observations[i],
                windows.initial_states[i],
                windows.known[i],
                points,
                shape,
                width=width,
            )
            done = i + 1
            bar.update()
            if path is not None and done - saved >= save_every:
                _save_cache(path, fingerprint, points, ll, failed, done)
                saved = done
    finally:
        bar.close()
        if path is not None and done > saved:
            _save_cache(path, fingerprint, points, ll, failed, done)
    log_prior = np.asarray(log_prior_density(mixture, points))
    return ReferencePosteriors(points, widths, shape, ll, log_prior, failed)
