"""`train` with `[train] method = "episodes"` (the default): empirical Bayes over whole
episodes, then neural posterior estimation. Resumable by stage.

1. `fit_episodes`: each training episode's hidden parameters and their Laplace
   covariance, from its closed-loop replay (`episodes.npz` in the run folder).
2. `deconvolve`: the prior, a `K`-component mixture with the estimates' errors taken
   out, put into the latent through the box map (`with_box_prior`).
3. `simulate_episode_pairs` + `fit_encoder`: the encoder fitted to windows of episodes
   simulated from that prior; a tenth of the simulated episodes validate.

See `_empirical.py` for why, and docs/belief.md for the measurements.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from ..._io import atomic_path
from ..._progress import progress_bar
from ...data import Dataset
from ..belief._checkpoint import RunError, write_leaves, write_metrics, write_run
from ..belief._config import ConfigError, TrainConfig, VAEConfig
from ..belief._data import dataset_fingerprint
from ..belief._empirical import is_box_map, with_box_prior
from ..belief._model import posterior_log_density
from ._deconvolve import deconvolve
from ._episodes import episode_tiles, fit_episodes
from ._refit import SimulatedPairs, fit_encoder
from ._simulated import simulate_episode_pairs

EPISODES_FILE = "episodes.npz"
MISFIT = 6.0  # standard deviations of the chi-square above the noise's expected misfit


def _say(progress: bool, text: str) -> None:
    if progress:
        from tqdm.auto import tqdm

        tqdm.write(text)


def _estimates(
    out: Path,
    dataset: Dataset,
    setup,
    train_config: TrainConfig,
    noise,
    progress: bool,
    devices=None,
) -> dict:
    path = out / EPISODES_FILE
    # What the estimates depend on: a file made from other data or settings is redone.
    meta = json.dumps(
        {
            "dataset": dataset_fingerprint(dataset),
            "grid": train_config.episode_grid,
            "iterations": train_config.episode_iterations,
            "noise": [float(v) for v in np.asarray(noise)],
        },
        sort_keys=True,
    )
    if path.is_file():
        try:
            with np.load(path, allow_pickle=False) as f:
                saved = {k: f[k] for k in f.files}
        except (OSError, ValueError):
            saved = {}
        if "fitted" in saved and "meta" in saved and str(saved["meta"]) == meta:
            return saved
    tiles = episode_tiles(setup.train_windows, setup.scenario.horizon)
    _say(progress, f"episode fit: {len(tiles.episodes)} training episodes, closed-loop replays")
    t0 = time.perf_counter()
    est = fit_episodes(
        setup.scenario,
        tiles,
        noise,
        grid=train_config.episode_grid,
        iterations=train_config.episode_iterations,
        misfit=MISFIT,
        devices=devices,
        progress=lambda i, m: _say(
            progress, f"  iteration {i}: mean -log-likelihood {m:.2f} per episode"
        ),
    )
    arrays = {
        "episodes": est.episodes,
        "estimates": est.estimates,
        "covariances": est.covariances,
        "nll": est.nll,
        "used": est.used,
        "fitted": est.fitted,
        "history": np.asarray(est.history),
        "seconds": np.asarray(time.perf_counter() - t0),
        "meta": np.asarray(meta),
    }
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            np.savez(f, **arrays)
    return arrays


def _split(pairs: SimulatedPairs, n_val: int) -> tuple[SimulatedPairs, SimulatedPairs]:
    cut = len(pairs.observations) - n_val
    head = jax.tree_util.tree_map(lambda a: a[:cut], pairs)
    tail = jax.tree_util.tree_map(lambda a: a[cut:], pairs)
    return head, tail


def _val_loss(model, pairs: SimulatedPairs) -> float:
    ok = np.asarray(pairs.converged)
    log_q = jax.jit(jax.vmap(posterior_log_density, in_axes=(None, 0, 0, 0)))(
        model, pairs.observations[ok], pairs.components[ok], pairs.latents[ok]
    )
    return float(-jnp.mean(log_q))


def train_by_episodes(
    dataset: Dataset,
    out: Path,
    setup,
    model,
    run: dict,
    *,
    model_config: VAEConfig,
    train_config: TrainConfig,
    progress: bool = True,
    devices: tuple | None = None,
) -> dict:
    """Run the three stages (module docstring) into the run folder `out` and return the
    run dictionary; `model` is the fresh model (`_initial_model`), `run` the fresh run
    record. A folder whose `episodes.npz` exists skips the episode fit. The replays' and
    simulations' solves are split over `devices` (`None`: one device)."""
    if not is_box_map(model):
        raise ConfigError(
            "[train] method = 'episodes' needs the latent to be the box map of the hidden "
            "parameters: [model] latent_dim absent (the hidden dimension), decoder_widths "
            "= [], decoder_output 'clip' or 'affine' (the defaults); or set [train] method "
            "= 'elbo'"
        )
    if not model.learn_prior:
        raise ConfigError("[train] method = 'episodes' learns the prior: [model] learned_prior")
    noise = np.asarray(model.noise_std)
    sensor = float(dataset.manifest.get("observation_noise", 0.0))
    t0 = time.perf_counter()
    est = _estimates(out, dataset, setup, train_config, noise, progress, devices)
    # Episodes whose replay failed or still misfits far beyond the noise (the restarts
    # of `fit_episodes` did not find their basin) have no trustworthy estimate: they
    # are left out of the prior, and counted.
    ok = est["fitted"]
    if ok.sum() < model.components:
        raise RunError(
            f"{out}: {int(ok.sum())} episode(s) replayed without a failed step, fewer than "
            f"the prior's {model.components} components"
        )
    prior = deconvolve(
        est["estimates"][ok], est["covariances"][ok], model.components, seed=train_config.seed
    )
    weights, means, stds = prior.weights, prior.means, prior.stds
    model = with_box_prior(model, weights, means, stds)
    _say(
        progress,
        "prior: "
        + "; ".join(
            f"weight {w:.3f}, mean {np.round(m, 4).tolist()}, std {np.round(s, 4).tolist()}"
            for w, m, s in zip(weights, means, stds, strict=True)
        ),
    )
    key = jax.random.PRNGKey(train_config.seed)
    n_sim = train_config.simulated_episodes
    n_val_ep = max(n_sim // 10, 1)
    bar = progress_bar(
        n_sim + n_val_ep, "simulating episodes from the prior", unit="episode", enabled=progress
    )
    done = [0]

    def tick(count, _total):
        if bar is not None:
            bar.update(count - done[0])
        done[0] = count

    pairs = simulate_episode_pairs(
        model,
        setup.scenario,
        n_sim + n_val_ep,
        key=jax.random.fold_in(key, 1),
        noise=sensor if sensor > 0 else float(np.mean(noise)),
        progress=tick,
        devices=devices,
    )
    if bar is not None:
        bar.close()
    per_episode = len(pairs.observations) // (n_sim + n_val_ep)
    fit_pairs, val_pairs = _split(pairs, n_val_ep * per_episode)
    fit = fit_encoder(
        model,
        fit_pairs,
        key=jax.random.fold_in(key, 2),
        steps=train_config.encoder_steps,
        batch_size=train_config.encoder_batch,
        learning_rate=train_config.encoder_learning_rate,
        progress=progress,
    )
    model, losses = fit.model, fit.losses
    val = _val_loss(model, val_pairs)
    wall = time.perf_counter() - t0
    entry = {
        "epoch": 1,
        "method": "episodes",
        "train_loss": float(np.mean(losses[-max(len(losses) // 20, 1) :])),
        "val_loss": val,
        "episodes_used": int(ok.sum()),
        "episodes_fitted": int(len(ok)),
        "episodes_failed_replay": int(np.sum(~est["used"])),
        "episodes_misfit": int(np.sum(est["used"] & ~est["fitted"])),
        "episode_fit_s": float(est["seconds"]),
        "episode_nll_history": [float(h) for h in est["history"]],
        "prior": {
            "weights": [float(w) for w in weights],
            "means": means.tolist(),
            "stds": stds.tolist(),
            "deconvolution": {
                "log_likelihood": prior.log_likelihood,
                "iterations": prior.iterations,
                "converged": prior.converged,
            },
        },
        "simulated_windows": int(len(fit_pairs.observations)),
        "simulated_converged": float(np.mean(np.asarray(pairs.converged))),
        "wall_s": wall,
        "epoch_s": wall,
    }
    run = dict(run, epoch=1, step=0, history=[entry], wall_s=wall)
    name = "model-00001.eqx"
    run["model"] = {"file": name, "sha256": write_leaves(out / name, model), "epoch": 1}
    write_run(out, run)
    write_metrics(out, run["history"])
    _say(
        progress,
        f"encoder: -log q(c, z | y) {entry['train_loss']:.3f} (fit), {val:.3f} (held-out "
        f"simulated episodes); {wall / 60:.1f} min",
    )
    return run
