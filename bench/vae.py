"""Structured-VAE benchmark on the paper's 700-episode intersection dataset.

Writes bench/results/vae.json for the default training (`--method episodes`) and
bench/results/vae_elbo.json for the paper's (`--method elbo`: the ELBO through the solver,
bench/configs/vae_intersection.toml) with
- train_to_plateau_min: whole-process wall minutes of `inverse-games train` until the
  model. The episodes method makes its model in one pass: the whole process. For the
  ELBO, until the validation loss has closed 99% of the gap between its first-epoch value
  and the best value of the run; `plateau_check` says whether the run was long enough
  (its last 20% of epochs improve the best value by less than 0.5%), and the model of
  that epoch is the one evaluated. With `--run pretrained:NAME` the shipped model is
  evaluated as it is, on the dataset it was trained on (checked by its fingerprint), and
  the time is the one its run.json recorded (`train_time_source` says so).
- posterior_1000_ms: 1000 posterior samples for one window (encoder once, decoder 1000
  times, jitted), median of 200 calls after warm-up, with the float32 copy of the model
  (`model.astype(jnp.float32)`, the real-time sampler); `posterior_1000_ms_float64` the
  same in float64.
- ELBO only: train_step_ms, one training step at batch 128 (solves, gradients, Adam),
  median over batches, with the warm-start cache of the finished run and from zeros; the
  mean Newton iterations of each; failed_solve_fraction, training solves that did not
  converge (masked), over the run and at the plateau epoch.
- the learned prior against the true one, likelihood-free: `prior_energy_distance` (two
  samples of the true prior give `prior_energy_distance_true_vs_true`),
  `prior_mode_weights`, `prior_mode_mean_error_std` (each mode's mean error in that
  mode's prior standard deviations, max over modes).
- the posterior against the true goals on every validation window
  (`posterior_mean_rmse_{early,late}_all`, late = start >= 30) and against the exact
  Bayesian posterior (true prior x the game likelihood on a `--grid`^2 grid of goals,
  `reference_posteriors`, cached next to the run) on `--windows` of them, half early and
  half late: `posterior_energy_distance` (mean over windows; the true prior's for scale),
  `true_mode_mass_abs_error` (mean |learned - exact| mass on the true goal's mode), and
  the posterior means' RMSE to the true goals beside the exact posterior's.
Figures go to docs/img/.

`--smoke` (tests/test_bench_smoke.py): the shipped model on an 8-episode dataset (its
dataset check skipped), 2 reference windows on a 4x4 grid, figures to `--out`/img.

Usage: python bench/vae.py [--method episodes|elbo] [--data DIR] [--run DIR|pretrained:NAME]
[--windows 60] [--grid 96] [--work DIR] [--out DIR] [--smoke] (the dataset and the run are
made in --work if missing: about 1.5 min, and 55 min (episodes) or 50 min (ELBO) on 2
cores; the reference about 15 s per window). bench/_vae_run.py holds its steps.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)
import equinox as eqx  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from inverse_games.data import load_dataset  # noqa: E402
from inverse_games.inference import (  # noqa: E402
    dataset_fingerprint,
    energy_distance,
    load_run,
    load_windows,
    mean_rmse,
    mode_mass,
    observation_model,
    pretrained,
    prior_report,
    reference_posteriors,
)

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from _bench import add_common_arguments, figures_dir, machine, start, write_json  # noqa: E402
from _private import components  # noqa: E402
from _vae_run import NOISE, ensure_dataset, ensure_run, plateau, time_posterior, time_train_steps  # noqa: E402

LATE = 30  # windows starting at step 30 or later are "late"


def _true_prior(mixture, n, seed):
    keys = jax.random.split(jax.random.PRNGKey(seed), n)
    return np.asarray(jax.vmap(lambda k: mixture.sample(key=k))(keys))


def prior_quality(run) -> dict:
    """The learned prior against the true one (likelihood-free)."""
    mixture = run.scenario.hidden_prior
    true_a, true_b = _true_prior(mixture, 4000, 3), _true_prior(mixture, 4000, 5)
    learned = np.asarray(run.model.sample_prior(4000, key=jax.random.PRNGKey(4)))
    rep = prior_report(learned, true_a, mixture)
    return {
        "prior_energy_distance": rep.energy_distance,
        "prior_energy_distance_true_vs_true": energy_distance(true_a, true_b),
        "prior_mode_weights": [float(w) for w in rep.mode_weights],
        "prior_mode_means": [[float(v) for v in m] for m in rep.mode_means],
        "prior_mode_stds": [[float(v) for v in m] for m in rep.mode_stds],
        "prior_mode_mean_error_std_per_mode": [float(e) for e in rep.mode_mean_error_std],
        "prior_mode_mean_error_std": float(np.max(rep.mode_mean_error_std)),
        "true_mode_weights": list(mixture.weights),
        "true_mode_means": [list(m) for m in mixture.means],
        "true_mode_stds": [list(m) for m in mixture.stds],
        "mode_names": list(mixture.names),
    }


def posterior_means(model, windows, n=400, seed=0) -> tuple[np.ndarray, np.ndarray]:
    """Posterior sample means `(N, d)` and the samples' share on each window's true mode."""
    sample = eqx.filter_jit(jax.vmap(lambda y, k: model.sample_posterior(y, n, key=k)))
    keys = jax.random.split(jax.random.PRNGKey(seed), len(windows))
    means, samples = [], []
    for a in range(0, len(windows), 512):
        s = np.asarray(sample(jnp.asarray(windows.observations[a : a + 512]), keys[a : a + 512]))
        means.append(s.mean(axis=1))
        samples.append(s)
    return np.concatenate(means), np.concatenate(samples)


def quality(run, dataset, n_windows: int, grid: int, cache: Path) -> tuple[dict, object, object]:
    """Posterior quality: against the true goals on every validation window, and
    against the exact posterior (true prior x the model's own likelihood, on a grid) on
    `n_windows` of them, half early (start < LATE) and half late."""
    scenario = run.scenario
    mixture = scenario.hidden_prior
    val = load_windows(dataset, "val")
    late = val.start >= LATE
    means, samples = posterior_means(run.model, val)
    true_c = components(mixture, val.truth)
    labels = components(mixture, samples.reshape(-1, samples.shape[-1])).reshape(samples.shape[:2])
    mass = np.mean(labels == true_c[:, None], axis=1)
    out = {
        "late_start": LATE,
        "validation_windows": len(val),
        "posterior_mean_rmse_early_all": mean_rmse(means, val.truth, ~late),
        "posterior_mean_rmse_late_all": mean_rmse(means, val.truth, late),
        "true_mode_mass_learned_mean": [float(mass[~late].mean()), float(mass[late].mean())],
    }
    rng = np.random.default_rng(0)
    early_idx, late_idx = np.nonzero(~late)[0], np.nonzero(late)[0]
    half = n_windows // 2
    pick = np.sort(
        np.concatenate(
            [
                rng.choice(early_idx, n_windows - half, replace=False),
                rng.choice(late_idx, half, replace=False),
            ]
        )
    )
    chosen = val.take(pick)
    obs_model = observation_model(scenario, run.model_config, run.train_config)
    ref = reference_posteriors(
        obs_model, run.model.noise_std, chosen, mixture, size=grid, prior_cutoff=30, cache=cache
    )
    key = jax.random.PRNGKey(1)
    prior_samples = _true_prior(mixture, 1000, 6)
    ed, ed_prior, mass_err, exact_means = [], [], [], []
    c_late = chosen.start >= LATE
    for i in range(len(chosen)):
        post = ref.posterior(i)
        k1, k2 = jax.random.split(jax.random.fold_in(key, i))
        exact = np.asarray(post.sample(1000, key=k1))
        learned = np.asarray(run.model.sample_posterior(chosen.observations[i], 1000, key=k2))
        ed.append(energy_distance(learned, exact))
        ed_prior.append(energy_distance(prior_samples, exact))
        c = int(components(mixture, chosen.truth[i : i + 1])[0])
        m_learned = float(np.mean(components(mixture, learned) == c))
        m_exact = mode_mass(post, mixture, c)
        mass_err.append(abs(m_learned - m_exact))
        exact_means.append(np.asarray(post.mean()))
    exact_means = np.asarray(exact_means)
    learned_means = means[pick]
    ed = np.asarray(ed)
    out.update(
        {
            "reference_windows": len(chosen),
            "grid": grid,
            "reference_failed_solve_fraction": float(
                np.sum(ref.failed) / np.sum(np.isfinite(ref.log_likelihood))
            ),
            "posterior_energy_distance": float(np.mean(ed)),
            "posterior_energy_distance_early_late": [
                float(ed[~c_late].mean()),
                float(ed[c_late].mean()),
            ],
            "posterior_energy_distance_median": float(np.median(ed)),
            "prior_energy_distance_to_exact": float(np.mean(ed_prior)),
            "true_mode_mass_abs_error": float(np.mean(mass_err)),
            "true_mode_mass_abs_error_p90": float(np.quantile(mass_err, 0.9)),
            "posterior_mean_rmse_early": mean_rmse(learned_means, chosen.truth, ~c_late),
            "posterior_mean_rmse_late": mean_rmse(learned_means, chosen.truth, c_late),
            "exact_posterior_mean_rmse_early": mean_rmse(exact_means, chosen.truth, ~c_late),
            "exact_posterior_mean_rmse_late": mean_rmse(exact_means, chosen.truth, c_late),
        }
    )
    return out, chosen, ref


def open_run(args, dataset) -> tuple[object, object, dict]:
    """(the model's run, the finished run, how long training took) for `--run`."""
    if str(args.run).startswith("pretrained:"):
        final = pretrained(str(args.run).split(":", 1)[1])
        trained_on = final.info["dataset"]["shards_sha256"]
        # A smoke run evaluates the shipped model on a tiny dataset: figures meaningless.
        if not args.smoke and dataset_fingerprint(dataset)["shards_sha256"] != trained_on:
            sys.exit(f"{args.data} is not the dataset {args.run} was trained on")
        last = final.history[-1]
        if last.get("method") == "episodes":
            seconds = last["episode_fit_s"] + final.info["wall_s"]
            p = {"epoch": 1, "epochs_run": 1, "minutes": seconds / 60, "method": "episodes"}
        else:
            p = plateau(final.history, final.history[-1]["wall_s"])
        p["train_time_source"] = f"{args.run}'s run.json (its recorded wall time)"
        return final, final, p
    timing = ensure_run(args.data, args.run, args.method)
    final = load_run(args.run)
    if final.history[-1].get("method") == "episodes":
        # One pass, no epochs: the time to the model is the whole process.
        minutes = timing["process_s"] / 60
        p = {"epoch": 1, "epochs_run": 1, "minutes": minutes, "method": "episodes"}
        return final, final, p
    p = plateau(final.history, timing["process_s"])
    return load_run(args.run, epoch=p["epoch"]), final, p


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=None, help="default in --work")
    parser.add_argument("--method", choices=["episodes", "elbo"], default="episodes")
    parser.add_argument("--run", default=None, help="run folder, or pretrained:NAME")
    parser.add_argument("--windows", type=int, default=60)
    parser.add_argument("--grid", type=int, default=96)
    add_common_arguments(parser)
    args = parser.parse_args()
    start(args)
    episodes_made = 8 if args.smoke else 700
    if args.smoke:  # the shipped model on 8 episodes, 2 reference windows on a 4^2 grid
        args.run, args.windows, args.grid = "pretrained:intersection", 2, 4
    if args.data is None:
        args.data = args.work / f"intersection-{episodes_made}-noise{NOISE}"
    pre = args.run is not None and str(args.run).startswith("pretrained:")
    if args.run is None:
        args.run = args.work / f"vae-intersection-{args.method}"
    elif not pre:
        args.run = Path(args.run)
    out_name = "vae.json" if args.method == "episodes" else "vae_elbo.json"
    ensure_dataset(args.data, episodes_made, 1 if args.smoke else 2)  # smoke: no pool
    dataset = load_dataset(args.data)
    run, final, p = open_run(args, dataset)
    history = final.history
    episodes = history[-1].get("method") == "episodes"
    if episodes != (args.method == "episodes"):
        sys.exit(f"{args.run} was not trained with the {args.method} method")
    print(f"{args.method}: {p['minutes']:.1f} min to the model (epoch {p['epoch']})")
    cache_dir = args.work / f"vae-reference-{args.method}" if pre else args.run
    cache_dir.mkdir(parents=True, exist_ok=True)
    y = jnp.asarray(load_windows(dataset, "val").observations[0])
    calls = 3 if args.smoke else 200
    post_ms = time_posterior(run.model, y, calls)
    post32_ms = time_posterior(run.model.astype(jnp.float32), y.astype(jnp.float32), calls)
    print(f"posterior_1000_ms float64 {post_ms:.3f}, float32 {post32_ms:.3f}")
    q = prior_quality(run)
    post, chosen, ref = quality(
        run, dataset, args.windows, args.grid, cache_dir / f"reference-{args.grid}.npz"
    )
    q.update(post)
    print(json.dumps(q, indent=1))
    result = {
        "machine": machine(),
        "dataset": str(args.data),
        "train_to_plateau_min": p["minutes"],
        "plateau": p,
        "posterior_1000_ms": post32_ms,
        "posterior_1000_ms_float64": post_ms,
        **q,
    }
    if episodes:
        result["episodes"] = {
            k: history[-1][k]
            for k in ("episodes_used", "episodes_fitted", "episode_fit_s", "prior", "val_loss")
        }
    elif not pre:  # the shipped run has no optimiser state to time steps from
        steps = time_train_steps(args.run, final, dataset)
        print(f"train_step_ms {steps}")
        failed = np.array([h["train_failed_fraction"] for h in history])
        result.update(
            {
                "train_step_ms": {k: v["ms"] for k, v in steps.items()},
                "train_step": steps,
                "warm_start_iterations_saved": 1
                - steps["warm"]["iterations_mean"] / steps["cold"]["iterations_mean"],
                "epoch_iterations_mean": [h["train_iterations_mean"] for h in history],
                "epoch_s": [h["epoch_s"] for h in history],
                "failed_solve_fraction": float(np.mean(failed)),
                "failed_solve_fraction_at_plateau": float(failed[p["epoch"] - 1]),
            }
        )
    write_json(args.out / out_name, result, indent=2)
    from _vae_figures import figures

    prefix = "vae_" if episodes else "vae_elbo_"
    figures(run, final, dataset, chosen, ref, prefix, cache_dir, args.grid, figures_dir(args))
    return 0


if __name__ == "__main__":
    sys.exit(main())
