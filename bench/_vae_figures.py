"""bench/vae.py's figures of the default model, into docs/img/: its learned prior beside
the true one, posterior snapshots along a left-turn validation episode, and the game
likelihood's landscape over goals for the first reference window."""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from inverse_games.inference import load_windows, observation_model, reference_posteriors

IMG = Path(__file__).resolve().parent.parent / "docs" / "img"


def figures(
    run, final, dataset, chosen, ref, prefix="vae_", cache: Path | None = None, grid=96, img=IMG
) -> None:
    """The figures of `run` into `img`/<prefix>*.png (the paper's model: `vae_elbo_`).
    The posterior snapshots carry the exact posterior's 50% and 90% contours (true prior
    x the model's own likelihood on a `grid`^2 grid; cached in folder `cache`)."""
    from inverse_games.viz import (
        plot_learned_prior,
        plot_learning_curve,
        plot_likelihood_landscape,
        plot_posterior_snapshots,
    )

    img = Path(img)
    img.mkdir(parents=True, exist_ok=True)
    scenario = run.scenario
    mixture = scenario.hidden_prior
    if final.history[-1].get("method") != "episodes":  # one pass: no learning curve
        plot_learning_curve(final.history, img / f"{prefix}learning_curve.png")
    true = jax.vmap(lambda k: mixture.sample(key=k))(jax.random.split(jax.random.PRNGKey(3), 4000))
    learned = run.model.sample_prior(4000, key=jax.random.PRNGKey(4))
    plot_learned_prior(scenario, learned, true, img / f"{prefix}prior.png")
    # Snapshots of the first left-turn validation episode.
    windows = load_windows(dataset, "val", skip_failed=False)
    left = [
        e
        for e in np.unique(windows.episode)
        if mixture.component(jnp.asarray(windows.truth[windows.episode == e][0])) == 0
    ]
    e = int(left[0]) if left else int(windows.episode[0])  # a tiny dataset may have none
    rows = {
        int(s): i
        for i, s in zip(
            np.nonzero(windows.episode == e)[0], windows.start[windows.episode == e], strict=True
        )
    }
    steps = [0, 15, 30, 45]
    samples = [
        np.asarray(
            run.model.sample_posterior(
                windows.observations[rows[k]], 1000, key=jax.random.PRNGKey(k)
            )
        )
        for k in steps
    ]
    snap = windows.take(np.array([rows[k] for k in steps]))
    obs_model = observation_model(scenario, run.model_config, run.train_config)
    exact_ref = reference_posteriors(
        obs_model,
        run.model.noise_std,
        snap,
        mixture,
        size=grid,
        prior_cutoff=30,
        cache=None if cache is None else cache / f"reference-snapshots-{grid}.npz",
    )
    exact = [
        np.asarray(exact_ref.posterior(i).sample(1000, key=jax.random.PRNGKey(100 + i)))
        for i in range(len(steps))
    ]
    eps = dataset.episodes("val")
    idx = int(np.nonzero(eps["episode"] == e)[0][0])
    plot_posterior_snapshots(
        scenario,
        eps["states"][idx],
        [k + scenario.horizon for k in steps],
        samples,
        windows.truth[rows[0]],
        img / f"{prefix}posterior.png",
        window=scenario.horizon,
        reference=exact,
    )
    # Likelihood landscape of the first reference window.
    plot_likelihood_landscape(
        scenario,
        ref.points,
        ref.shape,
        -ref.log_likelihood[0],
        chosen.truth[0],
        img / f"{prefix}likelihood.png",
    )
