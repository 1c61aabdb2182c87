"""`inverse-games train`: fit a structured VAE to a dataset (resumable)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from ._options import read_config


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--data", required=True, help="dataset folder (`inverse-games generate`)")
    parser.add_argument(
        "--out", required=True, help="run folder (created; resumed if it holds a run)"
    )
    parser.add_argument(
        "--config",
        default=None,
        help="TOML or JSON file with [model] and [train] tables (default: the authors' sizes, "
        "see VAEConfig and TrainConfig; a resumed run keeps its own)",
    )
    parser.add_argument(
        "--epochs", type=int, default=None, help="epochs in all (overrides the config)"
    )
    parser.add_argument(
        "--modalities",
        default="trajectory",
        help="what the belief reads: 'trajectory' (default), or 'image,trajectory' to add "
        "the camera frames (a dataset made with generate --frames; their features are "
        "computed and cached first), on a run trained by episodes",
    )
    parser.add_argument(
        "--backbone",
        default=None,
        help="visual features with --modalities image,...: efficientnet-lite0@96+cropN "
        "(default: the square around the opponent, N = a quarter of the frame's size, "
        "resized to 96 px), efficientnet-lite0 (the whole frame, pooled), "
        "efficientnet-lite0@224 (the whole frame resized to 224 px first) or pixels@N+cropN "
        "(the square's raw pixels, for --expert cnn; its default there)",
    )
    parser.add_argument(
        "--expert",
        choices=("mlp", "cnn"),
        default=None,
        help="the frame's network with --modalities image,... and the product fusion: "
        "'mlp' (default) on the backbone's features, or 'cnn', a small CNN trained end to "
        "end on the raw pixels of the opponent's square",
    )
    parser.add_argument(
        "--fusion",
        choices=("product", "joint"),
        default=None,
        help="how the frame enters the posterior with --modalities image,...: 'product' "
        "(default) of the trajectory "
        "posterior and a classifier of the intent from the frame, or 'joint', one network "
        "over both (see inverse_games.inference.MultiModalVAE)",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def _plots(out: Path, run: dict) -> None:
    from ..viz import plot_learning_curve

    plot_learning_curve(run["history"], out / "learning_curve.png")


def plot_prior(run, path: Path) -> None:
    """The run's learned prior beside the scenario's true one (4000 samples each), if the
    scenario has one."""
    import jax

    from ..viz import plot_learned_prior

    scenario = run.scenario
    if scenario.hidden_prior is None:
        return
    learned = run.model.sample_prior(4000, key=jax.random.PRNGKey(0))
    k = jax.random.split(jax.random.PRNGKey(1), 4000)
    true = jax.vmap(lambda kk: scenario.hidden_prior.sample(key=kk))(k)
    plot_learned_prior(scenario, learned, true, path)


def _modalities(text: str) -> set[str]:
    names = {m.strip() for m in text.split(",") if m.strip()}
    unknown = names - {"trajectory", "image"}
    if unknown or "trajectory" not in names:
        raise ValueError(
            f"--modalities: 'trajectory' or 'image,trajectory', got {text!r}"
            + (f" (unknown: {', '.join(sorted(unknown))})" if unknown else "")
        )
    return names


def _check_image_inputs(args, train_config, out: Path) -> None:
    """What `--modalities image,...` needs, checked before any training (which takes
    minutes): a dataset with frames, and a run trained by episodes."""
    from ..data import load_dataset
    from ..inference import TrainConfig

    if not load_dataset(args.data).manifest.get("frames"):
        raise ValueError(
            f"--modalities image: {args.data} has no frames; add them with the same "
            "`inverse-games generate ... --frames` command"
        )
    if train_config is not None:
        method = train_config.method
    elif (out / "run.json").is_file():  # a resumed run keeps its own configuration
        info = json.loads((out / "run.json").read_text())
        method = info.get("config", {}).get("train", {}).get("method")
    else:
        method = TrainConfig().method
    if method != "episodes":
        raise ValueError(
            f"--modalities image needs a run trained by episodes ([train] method = "
            f"'episodes', the default), got method {method!r}"
        )


def _image_stage(args, out: Path) -> None:
    """Cache the frames' features (once) and fit the image path of the run's belief
    (`_check_image_inputs` has checked the dataset's frames)."""
    from ..data import add_features, load_dataset
    from ..inference import FusionConfig, train_multimodal

    data = load_dataset(args.data)
    from ..perception import backbone

    expert = args.expert or "mlp"
    if args.backbone is None:  # the opponent's square: 24 pixels of a 96-pixel frame
        crop = 2 * max(4, round(int(data.manifest["frames"]["size"]) / 8))
        head = f"pixels@{crop}" if expert == "cnn" else "efficientnet-lite0@96"
        args.backbone = f"{head}+crop{crop}"
    if expert == "cnn" and not args.backbone.startswith("pixels@"):
        raise ValueError(
            f"--expert cnn is trained on raw pixels: --backbone pixels@N+cropN, got "
            f"{args.backbone!r}"
        )
    try:
        network = backbone(args.backbone)
        config = FusionConfig(fusion=args.fusion, expert=expert)
    except ValueError as err:
        raise ValueError(f"--backbone/--expert: {err}") from None
    key = add_features(args.data, network, progress=not args.quiet)
    entry = train_multimodal(
        load_dataset(args.data), out, backbone=key, config=config, progress=not args.quiet
    ).multimodal
    from ..viz import plot_image_fit

    png = plot_image_fit(entry, out / "image_path.png")
    print(
        f"{out}: image path ({args.fusion}) fitted on {entry['train_windows']} windows with "
        f"{key} features, {entry['wall_s'] / 60:.1f} min (best held-out loss at step "
        f"{entry['best_step']}); {png.name}"
    )


def run(args: argparse.Namespace) -> int:
    if args.epochs is not None and args.epochs < 1:
        raise ValueError(f"--epochs must be >= 1, got {args.epochs}")
    modalities = _modalities(args.modalities)
    if "image" not in modalities and (args.backbone or args.fusion or args.expert):
        raise ValueError(
            "--backbone, --fusion and --expert are settings of --modalities image,trajectory"
        )
    args.fusion = args.fusion or "product"
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out}: exists and is not a folder")
    import jax

    jax.config.update("jax_enable_x64", True)
    from ..inference import load_config, load_run, train

    model_config = train_config = None
    if args.config is not None:
        model_config, train_config = read_config(load_config, args.config)
    if "image" in modalities:
        _check_image_inputs(args, train_config, out)
    resumed = (out / "run.json").is_file()
    if "image" in modalities and resumed and "model" in json.loads((out / "run.json").read_text()):
        # The trajectory model is there: only the image path is (re)fitted.
        _image_stage(args, out)
        return 0
    if resumed:
        print(f"resuming the run in {out}")
    info = train(
        args.data,
        out,
        model_config=model_config,
        train_config=train_config,
        epochs=args.epochs,
        progress=not args.quiet,
        on_epoch=_plots,
        devices=jax.local_devices(),  # one per core (`use_all_cores` ran in `main`)
    ).info
    run = load_run(out)
    plot_prior(run, out / "prior.png")
    last = info["history"][-1]
    if last.get("method") == "episodes":
        print(
            f"{out}: prior from {last['episodes_used']} of {last['episodes_fitted']} training "
            f"episodes (closed-loop replays), encoder fitted on {last['simulated_windows']} "
            f"simulated windows (held-out -log q {last['val_loss']:.3f}), "
            f"{info['wall_s'] / 60:.1f} min of training; prior.png"
        )
        if "image" in modalities:
            _image_stage(args, out)
        return 0
    if "image" in modalities:
        raise ValueError("--modalities image needs a run trained by episodes ([train] method)")
    return _report_elbo(out, run, info, last)


def _report_elbo(out, run, info, last) -> int:
    print(
        f"{out}: {last['epoch']} epochs, validation -ELBO {last['val_loss']:.3f} (best at "
        f"epoch {run.best_epoch}), failed solves {100 * last['train_failed_fraction']:.2f}% "
        f"(training windows whose game the solver did not solve to tolerance: left out of "
        f"the step's loss), {info['wall_s'] / 60:.1f} min of training; learning_curve.png, "
        "prior.png"
    )
    return 0
