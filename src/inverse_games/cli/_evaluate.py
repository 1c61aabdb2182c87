"""`inverse-games evaluate`: the Monte Carlo planning study of a trained belief run."""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
from pathlib import Path

from ._options import apply_flags, read_config
from ._runs import RUN_HELP, open_run


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--run",
        dest="run_dir",
        required=True,
        metavar="RUN",
        help=RUN_HELP,
    )
    parser.add_argument(
        "--out", default="study", help="study folder (created; resumed if it holds a study)"
    )
    parser.add_argument("--trials", type=int, default=None, help="Monte Carlo trials (1500)")
    parser.add_argument("--seed", type=int, default=None, help="seed of the trials (0)")
    parser.add_argument(
        "--chunk",
        type=int,
        default=None,
        help="the most trials simulated together in lockstep (50; fewer when there are "
        "fewer trials than workers x 50, so that every worker has a chunk)",
    )
    parser.add_argument(
        "--steps", type=int, default=None, help="simulation steps per trial (the scenario's)"
    )
    parser.add_argument(
        "--planners",
        default=None,
        help="comma-separated planners: GT,B-PinE,B-MAP,R-MLE,BP-MLE,St-BP, B-PinE-exact "
        "(exact belief), or B-PinE variants such as B-PinE+paper, B-PinE+divergence+hedge "
        "(options: paper, divergence, horizon, hedge, risk, nomerge, medoid, mean, "
        "observed, tracked, camera); "
        "a planner with other settings is a [[study.planner]] table in --config; "
        "GT always runs",
    )
    parser.add_argument(
        "--config", default=None, help="TOML or JSON file with a [study] table (StudyConfig)"
    )
    parser.add_argument(
        "--workers",
        type=int,
        default=None,
        help="chunks run at once in worker processes (default: one per CPU), or Ray CPUs",
    )
    parser.add_argument(
        "--ray-address",
        default=None,
        help="run the chunks as Ray tasks: 'local' (a local Ray with --workers CPUs), 'auto', "
        "or a cluster address (needs pip install 'inverse-games[ray]')",
    )
    parser.add_argument(
        "--group",
        default=None,
        help="study one group of trials (S1, S2 or S3): screen trials with GT until "
        "--group-trials of them fall in the group, then run every planner on those "
        "(paired comparisons against B-PinE in table.md)",
    )
    parser.add_argument(
        "--group-trials", type=int, default=400, help="trials of --group to collect (400)"
    )
    parser.add_argument(
        "--threshold",
        default=None,
        help="collision threshold: 'reference' (default: the paper's rule measured once on "
        "thousands of trials, stored with the scenario), 'from-gt' (the smallest GT minimum "
        "distance of this study's own trials: the paper's rule exactly, for a large "
        "study), or a distance",
    )
    parser.add_argument(
        "--tracking",
        action="store_true",
        help="the vehicles track their plans through PID controllers on a lagging, "
        "saturating bicycle (observations with tracking error, as in the paper's CARLA "
        "study; [study] tracking = true)",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def _threshold(text: str) -> dict:
    """`--threshold`'s StudyConfig fields."""
    if text in ("reference", "from-gt"):
        return {"threshold": text, "collision_threshold": 0.0}
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise ValueError(
            f"--threshold must be 'reference', 'from-gt' or a positive distance, got {text!r}"
        )
    return {"collision_threshold": value}


def run(args: argparse.Namespace) -> int:
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out}: exists and is not a folder")
    workers = (os.cpu_count() or 1) if args.workers is None else args.workers
    if workers < 1:
        raise ValueError(f"--workers must be >= 1, got {workers}")
    import jax

    jax.config.update("jax_enable_x64", True)
    from ..evaluation import load_study_config, run_group_study, run_study

    planners = None
    if args.planners is not None:
        planners = tuple(p.strip() for p in args.planners.split(",") if p.strip())
    # The file's errors name the file, the flags' errors the flag.
    config = read_config(load_study_config, args.config)
    config = apply_flags(
        config,
        "study",
        {
            "trials": ("--trials", args.trials),
            "seed": ("--seed", args.seed),
            "chunk": ("--chunk", args.chunk),
            "steps": ("--steps", args.steps),
            "planners": ("--planners", planners),
            "tracking": ("--tracking", True if args.tracking else None),
        },
    )
    if args.threshold is not None:
        config = dataclasses.replace(config, **_threshold(args.threshold))
    if args.group is not None and args.group not in ("S1", "S2", "S3"):
        raise ValueError(f"--group must be S1, S2 or S3, got {args.group!r}")
    if args.group_trials < 1:
        raise ValueError(f"--group-trials must be >= 1, got {args.group_trials}")
    belief = open_run(args.run_dir)
    if (out / "study.json").is_file() or (out / "screen.json").is_file():
        print(f"resuming the study in {out}")
    kw = dict(workers=workers, ray_address=args.ray_address, progress=not args.quiet)
    if args.group is None:
        summary = run_study(belief, out, config, **kw).summary
    else:
        summary = run_group_study(
            belief, out, config, group=args.group, target=args.group_trials, **kw
        ).summary
        out = out / "study"
    print((out / "table.md").read_text())
    n = sum(per["GT"]["trials"] for per in summary.values() if "GT" in per)
    groups = ", ".join(f"{g} {per['GT']['trials']}" for g, per in summary.items() if "GT" in per)
    print(f"{out}: trials.csv, summary.json, table.md, figures/ ({n} trials: {groups})")
    return 0
