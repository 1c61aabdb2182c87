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

from ..._io import atomic_path
from ...scenarios import GoalMixture
from ..belief._likelihood import GameObservationModel
from ._grid import (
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


def _fingerprint(observation_model, noise, windows, box, shape, active) -> dict:
    from ...data import scenario_config

    solver = observation_model.solver
    fields = {f.name: getattr(solver, f.name) for f in dataclasses.fields(solver)}
    fp = {
        "version": CACHE_VERSION,
        "dtype": str(jnp.result_type(float)),
        "grid": list(shape),
        "box": [[float(v) for v in b] for b in box],
        "scenario": scenario_config(observation_model.scenario),
        "solver": {k: v for k, v in fields.items() if isinstance(v, int | float | str | None)},
        "segment": observation_model.segment,
        "noise_sha256": _digest(noise),
        "active_sha256": _digest(active),
        "windows": len(windows),
        "windows_sha256": _digest(windows.observations, windows.states, windows.known),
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
    noise: Float[Array, " k"],
    windows,
    mixture: GoalMixture,
    *,
    size: int | Sequence[int] = 64,
    prior_cutoff: float | None = None,
    cache: str | Path | None = None,
    save_every: int = 10,
    width: int | None = None,
    progress: bool = True,
) -> ReferencePosteriors:
    """Grid reference posteriors of every window (`grid_log_likelihood` per window).

    Args:
        observation_model, noise: the likelihood, as in `grid_log_likelihood`.
        windows: a `Windows` (its `observations`, `states`, `known`; `N` rows).
        mixture: the true prior; the grid covers its `box` with `size` cells per axis.
        prior_cutoff: if set, cells whose prior density is below `exp(-prior_cutoff)`
            times its largest are not solved (posterior mass 0 there): for a prior of
            narrow modes in a large box. `30` drops cells whose prior is below 1e-13 of
            the peak; for a Gaussian mode that is beyond 7.7 of its standard deviations,
            where a posterior could only put mass if the likelihood favoured it by more
            than 30 nats over the mode. Default: every cell.
        cache: an `.npz` file holding the log-likelihoods computed so far, rewritten
            atomically every `save_every` windows and when the loop stops (also by an
            exception or Ctrl-C), so a later call resumes at the first missing window and
            a finished one recomputes nothing. Its fingerprint (grid, box, scenario
            configuration, solver settings, segments, hashes of the noise, the active
            cells and the windows' arrays) must match: a cache of other settings is refused with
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
    log_prior = np.asarray(log_prior_density(mixture, points))
    active = np.ones(g, bool)
    if prior_cutoff is not None:
        active = log_prior >= np.max(log_prior) - float(prior_cutoff)
    ll, failed, done = np.full((n, g), np.nan), np.zeros(n, dtype=np.int64), 0
    fingerprint = path = None
    if cache is not None:
        path = Path(cache)
        fingerprint = _fingerprint(
            observation_model, noise, windows, mixture.box, shape, active.astype(float)
        )
        if path.exists():
            ll, failed, done = _load_cache(path, fingerprint, n, g)
    saved = done
    anchors = windows.anchors(observation_model.segment, observation_model.scenario.horizon)
    bar = tqdm(total=n, initial=done, disable=not progress, desc="reference", unit="window")
    try:
        for i in range(done, n):
            ll[i], failed[i] = grid_log_likelihood(
                observation_model,
                noise,
                windows.observations[i],
                anchors[i],
                windows.known[i],
                points,
                shape,
                width=width,
                active=None if prior_cutoff is None else active,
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
    return ReferencePosteriors(points, widths, shape, ll, log_prior, failed)
