"""bench/multimodal.py's parts run alone (`--part decoder|s1|cnn|tracking`): the image
decoder's figures, the S1-screened studies, the end-to-end CNN and the study with PID
tracking (bench/multimodal.py's docstring says what each measures)."""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import multimodal as mm  # bench/multimodal.py: its folders, runs and study figures
import numpy as np

from inverse_games.data import add_features, load_dataset
from inverse_games.evaluation import (
    StudyConfig,
    read_trials_csv,
    run_group_study,
    run_study,
    summarise,
    trial_inputs,
)
from inverse_games.inference import latent_targets, load_run, train_multimodal
from inverse_games.perception import backbone
from inverse_games.simulation import PIDTracking, simulate


def decoder_figures(run_folder: Path, variant: str, episodes: int, network: str) -> dict:
    """The image decoder `p(f | c, z)`, fitted on a copy of the run (the studies' run
    stays as it was): its held-out likelihood against a Gaussian that ignores the latent;
    from the frame alone at step 0, the true intent's mass by Bayes' rule over the decoder
    (`frame_log_posterior`) beside the frame expert's; and the frames' log-evidence
    `log p(f)`, of held-out frames of this variant against those of the other variant
    (another look of the cars: frames unlike the fitted ones)."""
    copy = run_folder.with_name(run_folder.name + "-decoder")
    data = load_dataset(mm.DATA / f"mm-{variant}-{episodes}")
    entry = (
        json.loads((copy / "run.json").read_text()).get("multimodal", {}) if copy.is_dir() else {}
    )
    if entry.get("backbone") != network or "image_decoder" not in entry:
        shutil.rmtree(copy, ignore_errors=True)
        shutil.copytree(run_folder, copy)
        entry = train_multimodal(data, copy, backbone=network, progress=False).multimodal.multimodal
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
        load_dataset(mm.DATA / f"mm-{other}-{episodes}").episode_features(network, "val")[:, ::5]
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


def s1_study(run_folder: Path, variant: str, target: int, workers: int) -> dict:
    """The S1-screened study (`run_group_study`): GT screens the variant's trials until
    `target` are in S1, then B-PinE with and without the camera play exactly those; the
    same figures as `study`, for S1."""
    out = mm.DATA / f"mm-{variant}-s1-{target}"
    config = StudyConfig(planners=("B-PinE", "B-PinE+camera"))  # GT always runs
    summary = run_group_study(
        load_run(run_folder), out, config, target=target, workers=workers
    ).summary
    keep = ("rate", "ci", "trials", "collisions", "min_distance_median", "paired")
    group = json.loads((out / "group.json").read_text())
    return {
        "S1": mm._study_figures({"S1": summary["S1"]}, keep)["S1"],
        "screened": group["screened"],
        "threshold": group["threshold"],
    }


def cnn_figures(variant: str, episodes: int, workers: int) -> dict:
    """The end-to-end alternative (`--part cnn`): the raw pixels of the opponent's square
    (`PIXELS`) cached with the variant's dataset, and a copy of its run whose frame expert
    is a small CNN trained on them (`FusionConfig(expert="cnn")`); the same image-only
    figure as the frozen backbone's, the fit's wall time, and the planning step's cost
    with this camera."""
    data = mm.DATA / f"mm-{variant}-{episodes}"
    source = mm.build(variant, episodes, workers, mm.BACKBONE)  # the studies' run, unchanged
    run = mm.DATA / f"mm-{variant}-{episodes}-run-cnn"
    if not (run / "run.json").is_file():
        shutil.copytree(source, run, dirs_exist_ok=True)
    tic = time.perf_counter()
    add_features(data, backbone(mm.PIXELS))
    cache_s = time.perf_counter() - tic
    entry = json.loads((run / "run.json").read_text()).get("multimodal", {})
    if entry.get("backbone") != mm.PIXELS:
        train_multimodal(load_dataset(data), run, backbone=mm.PIXELS, config=mm.CNN_FUSION)
        entry = json.loads((run / "run.json").read_text())["multimodal"]
    mass = mm.image_only_mass(run, variant, episodes, mm.PIXELS)
    return {
        "backbone": mm.PIXELS,
        "image_only_true_mode_mass": mass["image_trajectory"],
        "image_only_detail": mass,
        "fit_wall_s": entry["wall_s"],
        "best_step": entry["best_step"],
        "feature_cache_s": cache_s,
        **mm.step_ms(run),
    }


def tracking_figures(variant: str, episodes: int, trials: int, workers: int) -> dict:
    """`--part tracking`: the study of `study` on the first `trials` trials with the
    vehicles tracking their plans through PID controllers (`StudyConfig(tracking=True)`),
    beside the same trials of the 500-trial study without tracking (its rows, re-
    summarised with the same threshold), and the tracking error of GT's episodes."""
    run_folder = mm.build(variant, episodes, workers, mm.BACKBONE)
    run = load_run(run_folder)
    out = mm.DATA / f"mm-{variant}-study-{trials}-tracking"
    config = StudyConfig(trials=trials, planners=("GT", "B-PinE", "B-PinE+camera"), tracking=True)
    with_pid = run_study(run, out, config, workers=workers).summary
    threshold = with_pid["S1" if "S1" in with_pid else "S2"]["GT"]["threshold"]
    reference = mm.DATA / f"mm-{variant}-study-500-{mm.BACKBONE}" / "trials.csv"
    rows = [r for r in read_trials_csv(reference) if int(r["trial"]) < trials]
    without = summarise(rows, threshold=threshold)
    x0, params = trial_inputs(run.scenario, 0, 0, 16)
    gt = simulate(run.scenario, x0, params, tracking=PIDTracking())
    error = np.asarray(gt.tracking_error)
    return {
        "trials": trials,
        "threshold": threshold,
        "with_tracking": mm._study_figures(with_pid),
        "without_tracking": mm._study_figures(without),
        "tracking_error": {
            "median": float(np.median(error)), "p90": float(np.percentile(error, 90)),
            "max": float(error.max()), "episodes": len(error),
            "sensor_noise": float(run.scenario.sensor_noise),
        },
    }  # fmt: skip
