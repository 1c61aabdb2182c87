"""Print the README performance table from bench/results/*.json (markdown).

Writes nothing. `--results DIR` reads another folder's JSON files (a smoke run's: the
rows of the files it finds). Usage: python bench/report.py [--results DIR]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

RESULTS = Path(__file__).parent / "results"

TARGETS = {
    "solve_ms_median": ("warm-started solve (receding horizon)", "ms", "<= 2"),
    "cold_solve_ms_median": ("cold solve (zero initial guess)", "ms", "<= 10"),
    "batch_games_per_s": ("1024 random games, work-queue batch", "games/s", ">= 2000"),
    "batch_vmap_games_per_s": ("same batch, plain jax.vmap", "games/s", ""),
    "vjp_over_solve": ("one VJP / one cold solve", "", "<= 0.3"),
    "converged_fraction": ("converged (residual <= 1e-6), 1000 random games", "", ">= 0.995"),
}


def _arguments() -> None:
    global RESULTS
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--results", type=Path, default=RESULTS)
    RESULTS = parser.parse_args().results


def main() -> None:
    _arguments()
    solver = json.loads((RESULTS / "solver.json").read_text())
    m = solver["machine"]
    print(f"Machine: {m['cpu']}, {m['cores']} cores, jax {m['jax']} ({m['backend']}).\n")
    print("| figure | value | target |")
    print("|---|---|---|")
    for key, (label, unit, target) in TARGETS.items():
        if key not in solver:
            continue
        value = solver[key]
        text = f"{value:.3g} {unit}".strip() if isinstance(value, float) else str(value)
        print(f"| {label} (`{key}`) | {text} | {target} |")
    wide = solver.get("wide_converged_fraction")
    if wide:
        p99 = solver["wide_iterations_p99"]
        print(
            f"| converged, {solver['wide_instances']} games drawn wide "
            f"(`wide_converged_fraction`) | intersection {wide['intersection']:.3f}, "
            f"highway {wide['highway']:.3f} | >= 0.995 each |"
        )
        print(
            f"| Newton iterations, 99th percentile, wide (`wide_iterations_p99`) | "
            f"intersection {p99['intersection']:g}, highway {p99['highway']:g} | |"
        )
    if "mcplib_solved_fraction" in solver:
        failed = "; ".join(f.split(":")[0] for f in solver.get("mcplib_failed", [])) or "none"
        print(
            f"| MCPLIB (problem, start) pairs solved (`mcplib_solved_fraction`) | "
            f"{solver['mcplib_solved_fraction']:.3f} (failed: {failed}) | all |"
        )
    its = solver.get("iterations_percentiles_50_90_99_max")
    if its:
        pct = "/".join(f"{i:g}" for i in its)
        print(f"| Newton iterations, 50/90/99/100th percentile | {pct} | |")
    other_rows()
    peer = solver.get("nashopt", {})
    for name, row in peer.items():
        if not row.get("available"):
            continue
        print(
            f"| nashopt, {name.replace('_', ' ')}: solve time / ours | "
            f"{row['solve_s']:.3g} s / {1e3 * row['ours_solve_s']:.3g} ms "
            f"(x{row['time_ratio_nashopt_over_ours']:.0f}); same equilibrium: "
            f"{row['same_equilibrium']} (max control difference "
            f"{row['max_abs_control_difference']:.1e}, nashopt residual "
            f"{row['norm_residual']:.1e}) | |"
        )


def other_rows() -> None:
    """The rows of the simulation, collision, belief and planning files found."""
    sim_path = RESULTS / "simulate.json"
    if sim_path.exists():
        sim = json.loads(sim_path.read_text())
        print(
            f"| 700-episode intersection dataset, 53,200 steps (`dataset_700_s`) | "
            f"{sim['dataset_700_s']:.0f} s ({sim['episode_steps_per_s']:.0f} steps/s) | <= 120 s |"
        )
        print(
            f"| steps whose solve failed, fallback applied (`failed_step_fraction`) | "
            f"{sim.get('failed_step_fraction', float('nan')):.4f}: {sim['solve_failures']} in "
            f"{sim['episodes_with_failures']} of {sim['episodes']} episodes; smallest "
            f"distance {sim['min_distance_over_episodes']:.3f} | <= 0.001 |"
        )
    coll_path = RESULTS / "collision.json"
    if coll_path.exists():
        coll = json.loads(coll_path.read_text())
        for name in ("soft", "hard"):
            row = coll.get("variants", coll).get(name)
            if not row:
                continue
            print(
                f"| {coll.get('episodes', '')} dataset episodes, {name} collision avoidance | "
                f"smallest distance {row['min_distance']:.4f}, failed steps "
                f"{row['failed_steps']} in {row['episodes_with_failures']} episodes | |"
            )
    for vae_name in ("vae.json", "vae_elbo.json"):
        if (RESULTS / vae_name).exists():
            vae_rows(json.loads((RESULTS / vae_name).read_text()), vae_name)
    ev_path = RESULTS / "evaluate.json"
    if ev_path.exists():
        ev = json.loads(ev_path.read_text())
        print(
            f"| one B-PinE planning step, one episode (`bpine_step_ms`) | "
            f"{ev['bpine_step_ms']:.1f} ms (p90 {ev['bpine_step_ms_p90']:.1f}) | <= 20 |"
        )
        print(
            f"| one R-MLE planning step (`rmle_step_ms`) | {ev['rmle_step_ms']:.1f} ms "
            f"(p90 {ev['rmle_step_ms_p90']:.1f}) | |"
        )
        if "study_1500_min" in ev:
            study = f"{ev['study_1500_min']:.1f} min"
        else:
            study = (
                f"{ev['study_trials']} trials in {ev['study_min']:.1f} min; 1500 extrapolated "
                f"{ev['study_1500_min_extrapolated']:.0f} min"
            )
        name = "Monte Carlo study, six planners, 2 workers (`study_1500_min`)"
        print(f"| {name} | {study} | <= 60 |")


def vae_rows(vae: dict, name: str) -> None:
    """The belief's rows: the default training (vae.json) or the paper's (vae_elbo.json)."""
    p = vae["plateau"]
    what = "default (episodes)" if name == "vae.json" else "paper's (ELBO)"
    if p.get("method") == "episodes":
        how = "one pass"
    else:
        check = "met" if p["plateau_check"] else "NOT met"
        how = f"epoch {p['epoch']} of {p['epochs_run']}; long-run rule {check}"
    print(
        f"| `inverse-games train`, {what}, 700-episode intersection "
        f"(`train_to_plateau_min`) | {vae['train_to_plateau_min']:.1f} min ({how}) | <= 60 |"
    )
    print(
        f"| 1000 posterior samples, one window (`posterior_1000_ms`) | "
        f"{vae['posterior_1000_ms']:.3g} ms float32, "
        f"{vae['posterior_1000_ms_float64']:.3g} ms float64 | <= 1 |"
    )
    if "train_step" in vae:
        st = vae["train_step"]
        print(
            f"| one training step, batch 128 (`train_step_ms`) | warm-start cache "
            f"{st['warm']['ms']:.0f} ms ({st['warm']['iterations_mean']:.1f} Newton "
            f"iterations), from zeros {st['cold']['ms']:.0f} ms "
            f"({st['cold']['iterations_mean']:.1f}) | |"
        )
    if "failed_solve_fraction" in vae:
        print(
            f"| training solves not converged, masked (`failed_solve_fraction`) | "
            f"{vae['failed_solve_fraction']:.4f} | |"
        )
    rows = [
        ("worst prior mode-mean error, prior stds", "prior_mode_mean_error_std", "<= 1.0"),
        ("learned vs true prior, energy distance", "prior_energy_distance", "<= 0.01"),
        ("posterior mean to the true goal, late windows", "posterior_mean_rmse_late", "<= 0.03"),
        ("posterior vs exact, energy distance", "posterior_energy_distance", "<= 0.05"),
        ("mass on the true goal's mode vs exact", "true_mode_mass_abs_error", "<= 0.02"),
    ]
    for label, key, target in rows:
        if key not in vae:
            continue
        extra = ""
        if key == "posterior_mean_rmse_late" and "exact_posterior_mean_rmse_late" in vae:
            extra = f" (exact posterior: {vae['exact_posterior_mean_rmse_late']:.3f})"
        print(f"| {label} (`{key}`) | {vae[key]:.4f}{extra} | {target} |")
    w = ", ".join(
        f"{n} {lw:.2f} (true {tw:.2f})"
        for n, lw, tw in zip(
            vae["mode_names"], vae["prior_mode_weights"], vae["true_mode_weights"], strict=True
        )
    )
    print(f"| learned prior's mode weights (`prior_mode_weights`) | {w} | each within 0.05 |")


if __name__ == "__main__":
    main()
