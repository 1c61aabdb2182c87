"""Multi-modal benchmark: the belief with camera frames in the paper's two variants.

For each variant (`colour`: blue turns left, red goes straight; `type`: trucks never turn
left), on this machine:

1. a dataset of `--episodes` episodes with frames (`generate --cue V --frames`), the
   frames' `--backbone` features (default: EfficientNet-Lite0 of the 24-pixel square
   around the opponent, resized to 96; `efficientnet-lite0` pools the whole frame), and
   a run trained by episodes with the image path added (`train --modalities
   image,trajectory`; product fusion; refitted when the backbone changes);
2. `image_only_true_mode_mass`: on the held-out episodes' frames at step 0 (the opponent
   has just appeared: no window), the posterior mass on the true intent's mode from the
   frame alone, over the cued opponents (every opponent in `colour`, the trucks in
   `type`), beside the trajectory-only belief's value at the same moment (its prior);
3. `studies`: `--trials` trials of the variant's randomisation, B-PinE with the camera
   (`B-PinE+camera`: frame, features, posterior every step) against B-PinE on the same
   run without it (trajectory only), GT as the reference: collision rates per group with
   Wilson intervals and the paired comparison (McNemar), minimum distance, cost relative
   to GT, steering effort;
4. docs/img/mm_snapshot_<variant>.png: one held-out opponent's posterior at step 0
   (prior, frame only) and at step 15 (window, window + frame);
5. `mm_bpine_step_ms`: one B-PinE+camera planning step for one episode, perception
   included (median over the steps 16..75 of a replayed episode), and
   `perception_ms` (render + features of one frame); `frames_per_s` and
   `feature_ms_per_frame` are copied from bench/perception.py's results.

Writes bench/results/multimodal.json after each variant (a run of some variants keeps
the others' figures; `by_backbone` keeps each backbone's, and each study names the
backbone it ran with). Everything is resumable (datasets, runs and studies resume where
they stopped). About 75 minutes per variant on 2 cores with the defaults.

6. `--part s1` (run alone): `studies_s1`, the S1-screened study of each variant (GT
   screens trials until `--s1-trials` are in S1; B-PinE with and without the camera on
   exactly those, paired); `--part decoder`: `image_decoder`, the image decoder's
   figures (on copies of the runs, fitted with the image decoder); `--part cnn`:
   `end_to_end_cnn`, the small CNN trained end to end on the opponent's square of raw
   pixels (`pixels@24+crop24`, on copies of the runs): image-only mass, fit time, step
   cost; `--part tracking`: `tracking`, the study on `--tracking-trials` trials with the
   vehicles tracking their plans through PID controllers, beside the same trials of the
   study without.

Usage: python bench/multimodal.py [--episodes 300] [--trials 500] [--variants colour,type]
[--study-variants colour] [--backbone efficientnet-lite0@96+crop24]
[--part all|s1|decoder|cnn|tracking]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from inverse_games._io import atomic_path  # noqa: E402
from inverse_games.data import (  # noqa: E402
    FrameConfig,
    add_features,
    generate_dataset,
    load_dataset,
)
from inverse_games.evaluation import StudyConfig, make_planners, run_study, trial_inputs  # noqa: E402
from inverse_games.inference import FusionConfig, load_run, train, train_multimodal  # noqa: E402
from inverse_games.perception import backbone  # noqa: E402
from inverse_games.scenarios import Intersection  # noqa: E402
from inverse_games.simulation import simulate  # noqa: E402
from inverse_games.viz import plot_multimodal_posterior  # noqa: E402

HERE = Path(__file__).resolve().parent
BACKBONE = "efficientnet-lite0@96+crop24"  # object-centric: the square around the opponent
GLOBAL = "efficientnet-lite0"  # the first design: the whole frame, pooled
PIXELS = "pixels@24+crop24"  # the end-to-end alternative: the square's raw pixels
CNN_FUSION = FusionConfig(expert="cnn", decoder_widths=None, patience=1000)  # same net, 6x sooner


def build(variant: str, episodes: int, workers: int, network: str) -> Path:
    """Dataset with frames and features, and the run with the image path (resumable)."""
    data = HERE / "data" / f"mm-{variant}-{episodes}"
    run = HERE / "data" / f"mm-{variant}-{episodes}-run"
    scenario = Intersection(cue=variant)
    generate_dataset(
        scenario, data, episodes=episodes, seed=0, workers=workers, frames=FrameConfig()
    )
    add_features(data, backbone(network))
    info = json.loads((run / "run.json").read_text()) if (run / "run.json").is_file() else {}
    if "model" not in info:
        train(data, run)
    entry = json.loads((run / "run.json").read_text()).get("multimodal", {})
    # A new backbone or fusion setting refits the fusion; the trajectory model stays. The
    # image decoder is not the studies' business (the planners do not use it): a run
    # fitted without it is kept, and `--part decoder` fits one on a copy.
    wanted, stored = FusionConfig().to_dict(), dict(entry.get("config") or {})
    for name in ("decoder_widths", "decoder_steps"):
        wanted.pop(name), stored.pop(name, None)
    stored.setdefault("expert", "mlp")  # runs fitted before the CNN expert existed
    stored.setdefault("patience", None)  # ... and before early stopping had a patience
    if entry.get("backbone") != network or stored != wanted:
        train_multimodal(load_dataset(data), run, backbone=network)
    return run


def image_only_mass(run_folder: Path, variant: str, episodes: int, network: str) -> dict:
    """Mass on the true intent's mode at step 0 of the held-out episodes (module doc)."""
    data = load_dataset(HERE / "data" / f"mm-{variant}-{episodes}")
    run = load_run(run_folder)
    frames = data.episode_frames("val")
    feats = data.episode_features(network, "val")[:, 0]
    truth = data.episodes("val")["truth"]
    prior = run.scenario.hidden_prior
    intent = np.array([int(prior.component(jnp.asarray(g))) for g in truth])
    cued = np.ones(len(truth), bool) if variant == "colour" else frames["opponent_kind"] == 1
    keys = jax.random.split(jax.random.PRNGKey(0), len(truth))

    def mass(samples, k):
        comp = jax.vmap(prior.component)(samples)
        return jnp.mean(comp == k)

    frame_mass = [
        float(mass(run.model.sample_posterior(None, 2000, key=key, features=f), k))
        for f, key, k in zip(feats[cued], keys[cued], intent[cued], strict=True)
    ]
    prior_mass = [
        float(mass(run.model.sample_prior(2000, key=key), k))
        for key, k in zip(keys[cued], intent[cued], strict=True)
    ]
    return {
        "image_trajectory": float(np.mean(frame_mass)),
        "trajectory": float(np.mean(prior_mass)),
        "opponents": int(cued.sum()),
    }


def snapshot(run_folder: Path, variant: str, episodes: int, network: str) -> Path:
    """docs/img/mm_snapshot_<variant>.png: a held-out opponent that turns left (colour) or
    a truck (type), its frame at step 0 and its posterior from the prior alone (what the
    trajectory-only belief has then), the frame alone, and the first window with and
    without the frame (step 15)."""
    data = load_dataset(HERE / "data" / f"mm-{variant}-{episodes}")
    run = load_run(run_folder)
    frames = data.episode_frames("val")
    episodes_val = data.episodes("val")
    prior = run.scenario.hidden_prior
    truth = episodes_val["truth"]
    intent = np.array([int(prior.component(jnp.asarray(g))) for g in truth])
    pick = frames["opponent_kind"] == 1 if variant == "type" else intent == 0
    i = int(np.nonzero(pick)[0][0])
    feats = data.episode_features(network, "val")[i]
    window = int(data.manifest["window"])
    states = episodes_val["states"][i]
    windows = data.windows("val")  # the first window, as the sensor saw it (noisy)
    first = (windows["window_episode"] == episodes_val["episode"][i]) & (
        windows["window_start"] == 0
    )
    y = windows["observations"][np.argmax(first)]
    key = jax.random.PRNGKey(0)
    panels = {
        "step 0, no window: prior": run.model.sample_prior(1000, key=key),
        "step 0: frame only": run.model.sample_posterior(None, 1000, key=key, features=feats[0]),
        f"step {window}: window only": run.model.sample_posterior(y, 1000, key=key),
        f"step {window}: window + frame": run.model.sample_posterior(
            y, 1000, key=key, features=feats[window]
        ),
    }
    out = HERE.parent / "docs" / "img" / f"mm_snapshot_{variant}.png"
    plot_multimodal_posterior(
        run.scenario, frames["frames"][i, 0], states[0], panels, truth[i], out,
        title=f"{variant} cue: a held-out opponent's posterior ({network})",
    )  # fmt: skip
    return out


def decoder_figures(run_folder: Path, variant: str, episodes: int, network: str) -> dict:
    """The image decoder `p(f | c, z)`, fitted on a copy of the run (the studies' run
    stays as it was): its held-out likelihood against a Gaussian that ignores the latent;
    from the frame alone at step 0, the true intent's mass by Bayes' rule over the decoder
    (`frame_log_posterior`) beside the frame expert's; and the frames' log-evidence
    `log p(f)`, of held-out frames of this variant against those of the other variant
    (another look of the cars: frames unlike the fitted ones)."""
    import shutil

    from inverse_games.inference._train_multimodal import latent_targets

    copy = run_folder.with_name(run_folder.name + "-decoder")
    data = load_dataset(HERE / "data" / f"mm-{variant}-{episodes}")
    entry = (
        json.loads((copy / "run.json").read_text()).get("multimodal", {}) if copy.is_dir() else {}
    )
    if entry.get("backbone") != network or "image_decoder" not in entry:
        shutil.rmtree(copy, ignore_errors=True)
        shutil.copytree(run_folder, copy)
        entry = train_multimodal(data, copy, backbone=network, progress=False)
    model = load_run(copy).model
    feats = data.episode_features(network, "val")[:, 0]
    frames = data.episode_frames("val")
    truth = data.episodes("val")["truth"]
    intent, _ = latent_targets(model.base, truth)
    cued = np.ones(len(truth), bool) if variant == "colour" else frames["opponent_kind"] == 1
    keys = jax.random.split(jax.random.PRNGKey(0), len(truth))
    post = jax.vmap(lambda f, k: model.frame_log_posterior(f, key=k))(jnp.asarray(feats), keys)
    mass = np.exp(np.take_along_axis(np.asarray(post), intent[:, None], 1))[:, 0]

    def log_p(f):  # log p(f) (nats per feature), every frame of the val episodes
        f = f.reshape(-1, f.shape[-1])
        ks = jax.random.split(jax.random.PRNGKey(1), len(f))
        ev = jax.lax.map(
            lambda a: model.frame_log_evidence(a[0], key=a[1], n=64), (jnp.asarray(f), ks)
        )
        return np.asarray(jax.nn.logsumexp(ev + model.base.prior_log_weights, axis=1)) / f.shape[1]

    other = {"colour": "type", "type": "colour"}[variant]
    own = log_p(data.episode_features(network, "val")[:, ::5])
    alien = log_p(
        load_dataset(HERE / "data" / f"mm-{other}-{episodes}").episode_features(network, "val")[
            :, ::5
        ]
    )
    low = np.quantile(own, 0.01)
    decoder = entry["image_decoder"]
    return {
        "val_nll_per_feature": decoder["val_nll_per_feature"],
        "baseline_nll_per_feature": decoder["baseline_nll_per_feature"],
        "generative_true_mode_mass": float(mass[cued].mean()),
        "opponents": int(cued.sum()),
        "log_evidence_per_feature_median": float(np.median(own)),
        f"log_evidence_per_feature_median_{other}_frames": float(np.median(alien)),
        f"{other}_frames_below_own_1st_percentile": float(np.mean(alien < low)),
        # P(an own frame's evidence > an other variant's frame's): 0.5 tells nothing apart
        "evidence_auroc": float(np.mean(own[:, None] > alien[None, :])),
        "frames": [int(own.size), int(alien.size)],
    }


def study(run_folder: Path, variant: str, trials: int, workers: int, network: str) -> dict:
    run = load_run(run_folder)
    tag = "" if network == GLOBAL else f"-{network}"
    out = HERE / "data" / f"mm-{variant}-study-{trials}{tag}"
    config = StudyConfig(trials=trials, planners=("GT", "B-PinE", "B-PinE+camera"))
    return _study_figures(run_study(run, out, config, workers=workers))


def s1_study(run_folder: Path, variant: str, target: int, workers: int) -> dict:
    """The S1-screened study (`run_group_study`): GT screens the variant's trials until
    `target` are in S1, then B-PinE with and without the camera play exactly those; the
    same figures as `study`, for S1."""
    from inverse_games.evaluation import run_group_study

    out = HERE / "data" / f"mm-{variant}-s1-{target}"
    config = StudyConfig(planners=("B-PinE", "B-PinE+camera"))  # GT always runs
    summary = run_group_study(load_run(run_folder), out, config, target=target, workers=workers)
    keep = ("rate", "ci", "trials", "collisions", "min_distance_median", "paired")
    group = json.loads((out / "group.json").read_text())
    return {
        "S1": _study_figures({"S1": summary["S1"]}, keep)["S1"],
        "screened": group["screened"],
        "threshold": group["threshold"],
    }


def cnn_figures(variant: str, episodes: int, workers: int) -> dict:
    """The end-to-end alternative (`--part cnn`): the raw pixels of the opponent's square
    (`PIXELS`) cached with the variant's dataset, and a copy of its run whose frame expert
    is a small CNN trained on them (`FusionConfig(expert="cnn")`); the same image-only
    figure as the frozen backbone's, the fit's wall time, and the planning step's cost
    with this camera."""
    import shutil

    data = HERE / "data" / f"mm-{variant}-{episodes}"
    source = build(variant, episodes, workers, BACKBONE)  # the studies' run, unchanged
    run = HERE / "data" / f"mm-{variant}-{episodes}-run-cnn"
    if not (run / "run.json").is_file():
        shutil.copytree(source, run, dirs_exist_ok=True)
    tic = time.perf_counter()
    add_features(data, backbone(PIXELS))
    cache_s = time.perf_counter() - tic
    entry = json.loads((run / "run.json").read_text()).get("multimodal", {})
    if entry.get("backbone") != PIXELS:
        train_multimodal(load_dataset(data), run, backbone=PIXELS, config=CNN_FUSION)
        entry = json.loads((run / "run.json").read_text())["multimodal"]
    mass = image_only_mass(run, variant, episodes, PIXELS)
    return {
        "backbone": PIXELS,
        "image_only_true_mode_mass": mass["image_trajectory"],
        "image_only_detail": mass,
        "fit_wall_s": entry["wall_s"],
        "best_step": entry["best_step"],
        "feature_cache_s": cache_s,
        **step_ms(run),
    }


def tracking_figures(variant: str, episodes: int, trials: int, workers: int) -> dict:
    """`--part tracking`: the study of `study` on the first `trials` trials with the
    vehicles tracking their plans through PID controllers (`StudyConfig(tracking=True)`),
    beside the same trials of the 500-trial study without tracking (its rows, re-
    summarised with the same threshold), and the tracking error of GT's episodes."""
    from inverse_games.evaluation import read_trials_csv, summarise
    from inverse_games.simulation import PIDTracking

    run_folder = build(variant, episodes, workers, BACKBONE)
    run = load_run(run_folder)
    out = HERE / "data" / f"mm-{variant}-study-{trials}-tracking"
    config = StudyConfig(trials=trials, planners=("GT", "B-PinE", "B-PinE+camera"), tracking=True)
    with_pid = run_study(run, out, config, workers=workers)
    threshold = with_pid["S1" if "S1" in with_pid else "S2"]["GT"]["threshold"]
    reference = HERE / "data" / f"mm-{variant}-study-500-{BACKBONE}" / "trials.csv"
    rows = [r for r in read_trials_csv(reference) if int(r["trial"]) < trials]
    without = summarise(rows, threshold=threshold)
    x0, params = trial_inputs(run.scenario, 0, 0, 16)
    gt = simulate(run.scenario, x0, params, tracking=PIDTracking())
    error = np.asarray(gt.tracking_error)
    return {
        "trials": trials,
        "threshold": threshold,
        "with_tracking": _study_figures(with_pid),
        "without_tracking": _study_figures(without),
        "tracking_error": {
            "median": float(np.median(error)), "p90": float(np.percentile(error, 90)),
            "max": float(error.max()), "episodes": len(error),
            "sensor_noise": float(run.scenario.sensor_noise),
        },
    }  # fmt: skip


STUDY_KEYS = ("rate", "ci", "trials", "collisions", "min_distance_median",
              "relative_cost_median", "steering_median", "paired")  # fmt: skip


def _study_figures(summary: dict, keep: tuple[str, ...] = STUDY_KEYS) -> dict:
    """`summary`'s figures `keep` per group, the planners under the issue's names."""
    names = {"B-PinE": "trajectory", "B-PinE+camera": "image_trajectory", "GT": "GT"}
    return {
        group: {names[p]: {k: v for k, v in st.items() if k in keep} for p, st in per.items()}
        for group, per in summary.items()
    }


def step_ms(run_folder: Path) -> dict:
    run = load_run(run_folder)
    scenario = run.scenario
    planner = make_planners(scenario, run.model, StudyConfig(planners=("B-PinE+camera",)))[
        "B-PinE+camera"
    ]
    x0, params = trial_inputs(scenario, 0, 0, 8)
    x0, params = x0[:1], jax.tree_util.tree_map(lambda a: a[:1], params)
    gt = simulate(scenario, x0, params)
    sys.path.insert(0, str(HERE))
    from evaluate import replay_step_ms

    replay_step_ms(scenario, planner, gt.states, params)  # compile
    med, p90, _ = replay_step_ms(scenario, planner, gt.states, params)
    perception = planner.perception
    looks = perception.init(scenario, x0, params, key=jax.random.split(jax.random.PRNGKey(0), 1))
    perception.features(looks, gt.states[:, 10], 10)
    tic = time.perf_counter()
    for t in range(20):
        jax.block_until_ready(perception.features(looks, gt.states[:, t], t))
    return {"mm_bpine_step_ms": med, "mm_bpine_step_ms_p90": p90,
            "perception_ms": 1e3 * (time.perf_counter() - tic) / 20}  # fmt: skip


def perception_figures() -> dict:
    """`frames_per_s` (rendering) and `feature_ms_per_frame` (the backbone), as
    bench/perception.py measured them (bench/results/perception.json; `{}` before it has
    run), so that this file holds every figure of the camera's cost."""
    path = HERE / "results" / "perception.json"
    if not path.is_file():
        return {}
    measured = json.loads(path.read_text())
    out = {k: measured[k] for k in ("frames_per_s", "feature_ms_per_frame") if k in measured}
    return {**out, "perception_source": "bench/perception.py (bench/results/perception.json)"}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--episodes", type=int, default=300)
    parser.add_argument("--trials", type=int, default=500)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--variants", default="colour,type")
    parser.add_argument(
        "--study-variants", default=None, help="variants whose studies run (default: all)"
    )
    parser.add_argument("--backbone", default=BACKBONE, help=f"feature key (default {BACKBONE})")
    parser.add_argument(
        "--part", choices=("all", "decoder", "s1", "cnn", "tracking"), default="all",
        help="'decoder': only the image decoder's figures (image_decoder), on copies of the "
        "runs; 's1': only the S1-screened studies (studies_s1, --s1-trials S1 trials each); "
        "'cnn': only the end-to-end CNN on raw pixels (end_to_end_cnn), on copies of the runs; "
        "'tracking': only the study with PID tracking (tracking; --tracking-trials trials)",
    )  # fmt: skip
    parser.add_argument("--s1-trials", type=int, default=200)
    parser.add_argument("--tracking-trials", type=int, default=200)
    args = parser.parse_args()
    studied = args.variants if args.study_variants is None else args.study_variants
    sys.path.insert(0, str(HERE))
    from solver import machine

    out = HERE / "results" / "multimodal.json"
    # Each variant's figures are written as soon as they are measured; a run of some
    # variants keeps the others' from the existing file. The top-level figures are those
    # of `backbone`; `by_backbone` keeps every backbone's, and each study names its own.
    results = json.loads(out.read_text()) if out.is_file() else {}
    if results and "backbone" not in results:  # written before backbones were recorded
        keep = ("image_only_true_mode_mass", "image_only_detail", "mm_bpine_step_ms",
                "mm_bpine_step_ms_p90", "perception_ms")  # fmt: skip
        results["by_backbone"] = {GLOBAL: {k: results[k] for k in keep if k in results}}
        for per in results.get("studies", {}).values():
            per.setdefault("backbone", GLOBAL)
    results.update({"machine": machine(), "episodes": args.episodes, "trials": args.trials})
    results.update(perception_figures())
    if args.part in ("cnn", "tracking"):  # the top-level figures stay the studies'
        for variant in args.variants.split(","):
            if args.part == "cnn":
                figures = cnn_figures(variant, args.episodes, args.workers)
            else:
                figures = tracking_figures(
                    variant, args.episodes, args.tracking_trials, args.workers
                )
            print(variant, args.part, figures)
            place = {"cnn": "end_to_end_cnn", "tracking": "tracking"}[args.part]
            results.setdefault(place, {})[variant] = figures
            with atomic_path(out) as tmp:
                tmp.write_text(json.dumps(results, indent=1) + "\n")
        print(f"wrote {out}")
        return
    results["backbone"] = args.backbone
    mine = results.setdefault("by_backbone", {}).setdefault(args.backbone, {})
    if args.part in ("decoder", "s1"):
        for variant in args.variants.split(","):
            run = HERE / "data" / f"mm-{variant}-{args.episodes}-run"
            if args.part == "decoder":
                figures = decoder_figures(run, variant, args.episodes, args.backbone)
            else:
                figures = s1_study(run, variant, args.s1_trials, args.workers)
            print(variant, args.part, figures)
            place = {"decoder": "image_decoder", "s1": "studies_s1"}[args.part]
            results.setdefault(place, {})[variant] = {**figures, "backbone": args.backbone}
        with atomic_path(out) as tmp:
            tmp.write_text(json.dumps(results, indent=1) + "\n")
        print(f"wrote {out}")
        return
    for variant in args.variants.split(","):
        run = build(variant, args.episodes, args.workers, args.backbone)
        mass = image_only_mass(run, variant, args.episodes, args.backbone)
        print(variant, "image-only true-mode mass", mass)
        key = "truck" if variant == "type" else variant
        for place in (results, mine):
            place.setdefault("image_only_true_mode_mass", {})[key] = mass["image_trajectory"]
            place.setdefault("image_only_detail", {})[variant] = mass
        print("wrote", snapshot(run, variant, args.episodes, args.backbone))
        if variant in studied.split(","):
            figures = study(run, variant, args.trials, args.workers, args.backbone)
            results.setdefault("studies", {})[variant] = {**figures, "backbone": args.backbone}
        if variant == "colour" or "mm_bpine_step_ms" not in mine:
            step = step_ms(run)  # the per-step cost, one variant's run
            results.update(step)
            mine.update(step)
        with atomic_path(out) as tmp:
            tmp.write_text(json.dumps(results, indent=1) + "\n")
        print(f"wrote {out} ({variant})")


if __name__ == "__main__":
    main()
