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

The parts run alone are bench/_mm_parts.py. `--smoke` (tests/test_bench_smoke.py): the
colour variant on 4 episodes of 20 steps, a tiny training and fusion, no study, three
replayed steps, the figure to `--out`/img.

Usage: python bench/multimodal.py [--episodes 300] [--trials 500] [--variants colour,type]
[--study-variants colour] [--backbone efficientnet-lite0@96+crop24]
[--part all|s1|decoder|cnn|tracking] [--work DIR] [--out DIR] [--smoke]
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

from inverse_games.data import (  # noqa: E402
    FrameConfig,
    add_features,
    generate_dataset,
    load_dataset,
)
from inverse_games.evaluation import StudyConfig, make_planners, run_study, trial_inputs  # noqa: E402
from inverse_games.inference import (  # noqa: E402
    FusionConfig,
    TrainConfig,
    load_run,
    train,
    train_multimodal,
)
from inverse_games.perception import backbone  # noqa: E402
from inverse_games.scenarios import Intersection  # noqa: E402
from inverse_games.simulation import simulate  # noqa: E402
from inverse_games.viz import plot_multimodal_posterior  # noqa: E402

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.modules.setdefault("multimodal", sys.modules[__name__])  # one module for bench/_mm_parts.py
from _bench import WORK, add_common_arguments, figures_dir, machine, start, write_json  # noqa: E402

DATA = WORK  # the work folder (`--work`)
SMOKE = False  # `--smoke`: tiny training, fusion and replay (the module doc)
# The smoke setting's training and fusion: seconds, not a belief worth measuring.
SMOKE_TRAIN = TrainConfig(
    simulated_episodes=8, encoder_steps=20, encoder_batch=8, batch_size=8, seed=0
)
SMOKE_FUSION = FusionConfig(widths=(8,), steps=20, batch_size=8, seed=0, decoder_widths=None)
BACKBONE = "efficientnet-lite0@96+crop24"  # object-centric: the square around the opponent
GLOBAL = "efficientnet-lite0"  # the first design: the whole frame, pooled
PIXELS = "pixels@24+crop24"  # the end-to-end alternative: the square's raw pixels
CNN_FUSION = FusionConfig(expert="cnn", decoder_widths=None, patience=1000)  # same net, 6x sooner


def build(variant: str, episodes: int, workers: int, network: str) -> Path:
    """Dataset with frames and features, and the run with the image path (resumable)."""
    data = DATA / f"mm-{variant}-{episodes}"
    run = DATA / f"mm-{variant}-{episodes}-run"
    scenario = Intersection(cue=variant)
    steps = 20 if SMOKE else None  # the smoke setting: the first window and a few more
    generate_dataset(
        scenario, data, episodes=episodes, seed=0, workers=workers, frames=FrameConfig(),
        steps=steps,
    )  # fmt: skip
    add_features(data, backbone(network))
    info = json.loads((run / "run.json").read_text()) if (run / "run.json").is_file() else {}
    if "model" not in info:
        train(data, run, train_config=SMOKE_TRAIN if SMOKE else None, progress=not SMOKE,
              devices=jax.local_devices())  # fmt: skip
    entry = json.loads((run / "run.json").read_text()).get("multimodal", {})
    # A new backbone or fusion setting refits the fusion; the trajectory model stays. The
    # image decoder is not the studies' business (the planners do not use it): a run
    # fitted without it is kept, and `--part decoder` fits one on a copy.
    fusion = SMOKE_FUSION if SMOKE else FusionConfig()
    wanted, stored = fusion.to_dict(), dict(entry.get("config") or {})
    for name in ("decoder_widths", "decoder_steps"):
        wanted.pop(name), stored.pop(name, None)
    stored.setdefault("expert", "mlp")  # runs fitted before the CNN expert existed
    stored.setdefault("patience", None)  # ... and before early stopping had a patience
    if entry.get("backbone") != network or stored != wanted:
        train_multimodal(load_dataset(data), run, backbone=network, config=fusion)
    return run


def image_only_mass(run_folder: Path, variant: str, episodes: int, network: str) -> dict:
    """Mass on the true intent's mode at step 0 of the held-out episodes (module doc)."""
    data = load_dataset(DATA / f"mm-{variant}-{episodes}")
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


def snapshot(run_folder: Path, variant: str, episodes: int, network: str, img: Path) -> Path:
    """`img`/mm_snapshot_<variant>.png (docs/img/): a held-out opponent that turns left (colour) or
    a truck (type), its frame at step 0 and its posterior from the prior alone (what the
    trajectory-only belief has then), the frame alone, and the first window with and
    without the frame (step 15)."""
    data = load_dataset(DATA / f"mm-{variant}-{episodes}")
    run = load_run(run_folder)
    frames = data.episode_frames("val")
    episodes_val = data.episodes("val")
    prior = run.scenario.hidden_prior
    truth = episodes_val["truth"]
    intent = np.array([int(prior.component(jnp.asarray(g))) for g in truth])
    pick = frames["opponent_kind"] == 1 if variant == "type" else intent == 0
    i = int(np.nonzero(pick)[0][0]) if pick.any() else 0  # a tiny dataset may have none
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
    img.mkdir(parents=True, exist_ok=True)
    out = img / f"mm_snapshot_{variant}.png"
    plot_multimodal_posterior(
        run.scenario, frames["frames"][i, 0], states[0], panels, truth[i], out,
        title=f"{variant} cue: a held-out opponent's posterior ({network})",
    )  # fmt: skip
    return out


def study(run_folder: Path, variant: str, trials: int, workers: int, network: str) -> dict:
    run = load_run(run_folder)
    tag = "" if network == GLOBAL else f"-{network}"
    out = DATA / f"mm-{variant}-study-{trials}{tag}"
    config = StudyConfig(trials=trials, planners=("GT", "B-PinE", "B-PinE+camera"))
    return _study_figures(run_study(run, out, config, workers=workers).summary)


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
    gt = simulate(scenario, x0, params, steps=21 if SMOKE else None)
    from evaluate import replay_step_ms

    first = 18 if SMOKE else 16  # the smoke setting: three measured steps
    replay_step_ms(scenario, planner, gt.states, params, first=first)  # compile
    med, p90, _ = replay_step_ms(scenario, planner, gt.states, params, first=first)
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


def _write(results: dict, out: Path) -> None:
    write_json(out, results)


def main() -> None:
    global DATA, SMOKE
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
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
    add_common_arguments(parser)
    args = parser.parse_args()
    start(args)
    DATA, SMOKE = args.work, args.smoke
    if args.smoke:
        args.episodes, args.variants, args.study_variants, args.part = 4, "colour", "", "all"
        args.workers = 1  # no process pool for 4 episodes
    studied = args.variants if args.study_variants is None else args.study_variants
    out = args.out / "multimodal.json"
    # Each variant's figures are written as soon as they are measured; a run of some
    # variants or parts keeps the others' from the existing file. The top-level figures
    # are those of `backbone`; `by_backbone` keeps every backbone's, and each study names
    # its own.
    results = json.loads(out.read_text()) if out.is_file() else {}
    results.update({"machine": machine(), "episodes": args.episodes, "trials": args.trials})
    results.update(perception_figures())
    if args.part != "all":
        import _mm_parts

        places = {"cnn": "end_to_end_cnn", "tracking": "tracking", "decoder": "image_decoder",
                  "s1": "studies_s1"}  # fmt: skip
        for variant in args.variants.split(","):
            run = DATA / f"mm-{variant}-{args.episodes}-run"
            if args.part == "cnn":
                figures = _mm_parts.cnn_figures(variant, args.episodes, args.workers)
            elif args.part == "tracking":
                trials = args.tracking_trials
                figures = _mm_parts.tracking_figures(variant, args.episodes, trials, args.workers)
            elif args.part == "decoder":
                figures = _mm_parts.decoder_figures(run, variant, args.episodes, args.backbone)
            else:
                figures = _mm_parts.s1_study(run, variant, args.s1_trials, args.workers)
            if args.part in ("decoder", "s1"):  # these name the backbone they ran with
                figures = {**figures, "backbone": args.backbone}
            print(variant, args.part, figures)
            results.setdefault(places[args.part], {})[variant] = figures
            _write(results, out)
        return
    results["backbone"] = args.backbone
    mine = results.setdefault("by_backbone", {}).setdefault(args.backbone, {})
    for variant in args.variants.split(","):
        run = build(variant, args.episodes, args.workers, args.backbone)
        mass = image_only_mass(run, variant, args.episodes, args.backbone)
        print(variant, "image-only true-mode mass", mass)
        key = "truck" if variant == "type" else variant
        for place in (results, mine):
            place.setdefault("image_only_true_mode_mass", {})[key] = mass["image_trajectory"]
            place.setdefault("image_only_detail", {})[variant] = mass
        print("wrote", snapshot(run, variant, args.episodes, args.backbone, figures_dir(args)))
        if variant in studied.split(","):
            figures = study(run, variant, args.trials, args.workers, args.backbone)
            results.setdefault("studies", {})[variant] = {**figures, "backbone": args.backbone}
        if variant == "colour" or "mm_bpine_step_ms" not in mine:
            step = step_ms(run)  # the per-step cost, one variant's run
            results.update(step)
            mine.update(step)
        _write(results, out)


if __name__ == "__main__":
    main()
