"""Highway study of the structured VAE (the paper's auxiliary experiment).

A one-dimensional latent (configs/highway.toml) trained on 20,000 highway windows (330
episodes x 61 windows): does the learned prior recover the true bimodal mixture of the
rear car's desired speed, and is the posterior narrow for a free-flowing rear car and
broad for one blocked behind a slower ego (whose own desired speed it cannot show)?

Writes bench/results/vae_highway.json (learned prior's two modes against the truth;
posterior spreads against the exact grid posterior, true prior x game likelihood, 400
cells) and docs/img/vae_highway.png.

`--smoke` (tests/test_bench_smoke.py): 4 episodes of 20 steps, one epoch of
bench/configs/smoke_highway.toml, a 16-cell grid, any two validation windows, the figure
to `--out`/img.

Usage: python bench/vae_highway.py [--data DIR] [--run DIR] [--work DIR] [--out DIR] [--smoke]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)
import numpy as np  # noqa: E402

from inverse_games.data import generate_dataset, load_dataset  # noqa: E402
from inverse_games.inference import (  # noqa: E402
    energy_distance,
    load_run,
    load_windows,
    mixture_modes,
    observation_model,
    reference_posteriors,
)
from inverse_games.scenarios import Highway  # noqa: E402
from inverse_games.viz import plot_densities_1d  # noqa: E402

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))
from _bench import add_common_arguments, figures_dir, machine, start, write_json  # noqa: E402


def pick_windows(val, horizon: int, smoke: bool = False) -> dict[str, int]:
    """A free-flowing rear car (slower than the ego wants to go: it drives its own desired
    speed) and a blocked one (wants to go much faster than the ego, and is held at the
    ego's speed in the window)."""
    obs = val.observations.reshape(len(val), horizon, 2)
    ego_desired, rear_desired = val.known[:, 0], val.truth[:, 0]
    speed_gap = np.abs(obs[:, -1, 1] - obs[:, -1, 0])
    free = np.nonzero(
        (rear_desired < ego_desired - 3.0) & (np.abs(obs[:, -1, 1] - rear_desired) < 0.3)
    )[0]
    blocked = np.nonzero((rear_desired > ego_desired + 4.0) & (speed_gap < 0.3))[0]
    if smoke:  # a tiny dataset may hold neither: any two windows
        return {"free-flowing": 0, "blocked": len(val) - 1}
    if len(free) == 0 or len(blocked) == 0:
        raise RuntimeError("no free-flowing or no blocked window in the validation split")
    return {"free-flowing": int(free[len(free) // 2]), "blocked": int(blocked[len(blocked) // 2])}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=None, help="default in --work")
    parser.add_argument("--run", type=Path, default=None, help="default in --work")
    add_common_arguments(parser)
    args = parser.parse_args()
    start(args)
    episodes = 4 if args.smoke else 330
    args.data = args.data or args.work / f"highway-{episodes}"
    args.run = args.run or args.work / ("vae-highway-smoke" if args.smoke else "vae-highway")
    config = (
        HERE / "configs" / "smoke_highway.toml" if args.smoke else ROOT / "configs" / "highway.toml"
    )
    if not (args.data / "manifest.json").is_file():
        generate_dataset(
            Highway(), args.data, episodes=episodes, seed=0, workers=1 if args.smoke else 2,
            steps=20 if args.smoke else None,
        )  # fmt: skip
    timing = args.run / "bench_timing.json"
    if not timing.is_file():
        cmd = ["inverse-games", "train", "--data", str(args.data), "--out", str(args.run)]
        cmd += ["--config", str(config), "--quiet"]
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True)
        timing.write_text(json.dumps({"process_s": time.perf_counter() - t0}))
    process_s = json.loads(timing.read_text())["process_s"]
    run = load_run(args.run)
    scenario = run.scenario
    mixture = scenario.hidden_prior
    dataset = load_dataset(args.data)
    learned = np.asarray(run.model.sample_prior(20000, key=jax.random.PRNGKey(0)))
    modes = mixture_modes(learned, mixture)
    val = load_windows(dataset, "val")
    picked = pick_windows(val, scenario.horizon, args.smoke)
    chosen = val.take(np.array(list(picked.values())))
    obs_model = observation_model(scenario, run.model_config, run.train_config)
    ref = reference_posteriors(
        obs_model,
        run.model.obs_std,
        chosen,
        mixture,
        size=16 if args.smoke else 400,
        progress=False,
    )
    x = np.linspace(0.0, scenario.max_speed, 400)
    prior_density = sum(
        w * np.exp(-0.5 * ((x - m[0]) / s[0]) ** 2) / (s[0] * np.sqrt(2 * np.pi))
        for w, m, s in zip(mixture.weights, mixture.means, mixture.stds, strict=True)
    )
    panels = [
        {
            "title": "learned prior vs the true mixture",
            "samples": learned[:, 0],
            "samples_label": "learned prior",
            "curve": (x, prior_density),
            "curve_label": "true mixture",
        }
    ]
    posts = {}
    for i, (name, row) in enumerate(picked.items()):
        post = ref.posterior(i)
        centres, probs = post.marginal(0)
        exact = np.asarray(post.sample(2000, key=jax.random.PRNGKey(10 + i)))
        samples = np.asarray(
            run.model.sample_posterior(chosen.observations[i], 2000, key=jax.random.PRNGKey(i))
        )
        posts[name] = {
            "window": row,
            "ego_desired_speed": float(chosen.known[i, 0]),
            "rear_desired_speed": float(chosen.truth[i, 0]),
            "learned_mean": float(samples.mean()),
            "learned_std": float(samples.std()),
            "exact_mean": float(np.asarray(post.mean())[0]),
            "exact_std": float(np.sqrt(np.asarray(post.covariance())[0, 0])),
            "energy_distance": float(energy_distance(samples, exact)),
        }
        panels.append(
            {
                "title": f"{name} rear car (ego wants {chosen.known[i, 0]:.1f} m/s)",
                "samples": samples[:, 0],
                "samples_label": "learned posterior",
                "curve": (np.asarray(centres), np.asarray(probs) / float(post.widths[0])),
                "curve_label": "exact posterior",
                "truth": chosen.truth[i, 0],
            }
        )
    img = figures_dir(args)
    img.mkdir(parents=True, exist_ok=True)
    plot_densities_1d(
        panels,
        img / "vae_highway.png",
        xlabel="rear car's desired speed [m/s]",
        range_=(0.0, scenario.max_speed),
    )
    result = {
        "machine": machine(),
        "train_windows": run.info["sizes"]["train_windows"],
        "epochs": len(run.history),
        "train_process_min": process_s / 60,
        "best_val_loss": min(h["val_loss"] for h in run.history),
        "failed_solve_fraction": float(np.mean([h["train_failed_fraction"] for h in run.history])),
        "prior_mode_weights": [float(w) for w in modes.weights],
        "prior_mode_means": [float(m[0]) for m in modes.means],
        "true_mode_weights": list(mixture.weights),
        "true_mode_means": [m[0] for m in mixture.means],
        "posteriors": posts,
    }
    print(json.dumps(result, indent=1))
    write_json(args.out / "vae_highway.json", result, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
