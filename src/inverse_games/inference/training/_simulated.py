"""Windows of whole episodes simulated from the model's prior: the encoder's training
pairs (neural posterior estimation with the scenario's own closed-loop simulator).

Why. Given a prior over the hidden parameters, the posterior of a window is fixed by the
way windows are made: receding-horizon play from the scenario's initial states, cut
into windows and observed with the sensor noise. Simulating exactly that, with hidden
parameters drawn from the prior, gives pairs `(c, z) -> y` from the model's joint
distribution; an encoder trained to maximise `E log q(c, z | y)` on them converges to
the posterior `p(c, z | y)` of that joint (the KL from the true posterior to `q`,
averaged over windows, is what the loss minimises up to a constant). No game is solved
at inference time, and none is differentiated here: one episode of `S` steps costs `S`
batched warm-started solves for its `S - W + 1` windows (`simulate`), a twentieth of
a one-step-ahead prediction of each window.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import PRNGKeyArray

from ...data import extract_windows
from ...scenarios import AbstractScenario, flat_params
from ...simulation import simulate
from ..belief._model import StructuredVAE
from ._refit import SimulatedPairs


def simulate_episode_pairs(
    model: StructuredVAE,
    scenario: AbstractScenario,
    episodes: int,
    *,
    key: PRNGKeyArray,
    noise: float,
    window: int | None = None,
    chunk: int = 250,
    progress=None,
    devices=None,
) -> SimulatedPairs:
    """`episodes` episodes of `scenario`, their hidden parameters `theta = decode(z, c)`
    with `(c, z)` drawn from the model's prior (the other parameters and the initial
    state from the scenario's own sampler), simulated in lockstep `chunk` at a time and
    cut into windows of `window` steps (default the game's horizon) with Gaussian
    sensor noise of std `noise` (observation units). Windows containing a failed
    simulation step are flagged unconverged. `progress(done, total)` after each chunk.
    `devices`: the simulations' solves are split over them (`simulate`)."""
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ValueError(
            f"simulate_episode_pairs: episodes must be a positive integer, got {episodes!r}"
        )
    if not noise >= 0:
        raise ValueError(f"simulate_episode_pairs: noise must be >= 0, got {noise}")
    window = scenario.horizon if window is None else int(window)
    parts = []
    for i, a in enumerate(range(0, episodes, chunk)):
        n = min(chunk, episodes - a)
        k_ep, k_c, k_z, k_y = jax.random.split(jax.random.fold_in(key, i), 4)
        # Full chunks only: one compiled shape; the extra episodes are dropped.
        x0, params = scenario.sample_episodes(jax.random.split(k_ep, chunk))
        c = jax.random.categorical(k_c, model.prior_log_weights, shape=(chunk,))
        means, stds = model.prior_gaussians
        z = means[c] + stds[c] * jax.random.normal(k_z, (chunk, model.latent_dim), means.dtype)
        theta = jax.vmap(model.decode)(z, c)
        params = jax.vmap(scenario.with_hidden)(flat_params(params), theta)
        batch = simulate(scenario, x0, params, devices=devices)
        states = np.asarray(batch.states)[:n]
        failures = np.asarray(batch.failures)[:n]
        observed_all = np.asarray(jax.vmap(scenario.observe)(batch.states))[:n]
        rng = np.random.default_rng(np.asarray(jax.random.key_data(k_y)).ravel().tolist())
        ys, cs, zs, ok = [], [], [], []
        for e in range(n):
            starts, _, observed = extract_windows(states[e], observed_all[e], window)
            steps = starts[:, None] + np.arange(window)[None]
            ys.append(observed + noise * rng.standard_normal(observed.shape))
            cs.append(np.full(len(starts), int(c[e])))
            zs.append(np.repeat(np.asarray(z[e])[None], len(starts), 0))
            ok.append(~failures[e][steps].any(axis=1))
        parts.append([np.concatenate(p) for p in (ys, cs, zs, ok)])
        if progress is not None:
            progress(a + n, episodes)
    y, c, z, ok = (np.concatenate(p) for p in zip(*parts, strict=True))
    return SimulatedPairs(
        observations=jnp.asarray(y),
        components=jnp.asarray(c),
        latents=jnp.asarray(z),
        weights=jnp.ones(len(y), y.dtype),
        converged=jnp.asarray(ok & np.all(np.isfinite(y), axis=1)),
    )
