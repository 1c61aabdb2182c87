"""`inverse-games generate`: simulate an interaction dataset (resumable)."""

from __future__ import annotations

import argparse
import importlib.util
import os
from pathlib import Path

from ..scenarios import SCENARIOS

# Mirrors `inverse_games.data._generate` (not imported here: `--help` stays fast).
MAX_CHUNK = 200
MIN_CHUNKS = 4


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--scenario",
        choices=sorted(SCENARIOS),
        default="intersection",
        help="what to simulate (default: %(default)s)",
    )
    parser.add_argument(
        "--episodes", type=int, default=700, help="number of episodes (default: %(default)s)"
    )
    parser.add_argument(
        "--out", required=True, help="dataset folder (created; resumed if it holds one)"
    )
    parser.add_argument("--seed", type=int, default=0, help="random seed (default: %(default)s)")
    parser.add_argument(
        "--chunk",
        type=int,
        default=None,
        help="episodes per shard, simulated in lockstep; each shard is kept as soon as it is "
        "written, so Ctrl-C loses at most the chunks in flight, one per worker (default: "
        f"balanced, each at most {MAX_CHUNK} episodes and at most 1/{MIN_CHUNKS} of the "
        "dataset, rounded up: 700 episodes -> 4 x 175; a resumed folder keeps its chunking)",
    )
    parser.add_argument(
        "--noise",
        type=float,
        default=None,
        help="std of Gaussian observation noise, in the observations' units (default: the "
        "scenario's sensor_noise: intersection 0.01, highway 0.2 m/s; 0 for the paper's "
        "noise-free data)",
    )
    parser.add_argument(
        "--val-fraction",
        type=float,
        default=0.2,
        help="fraction of episodes held out for validation (default: %(default)s)",
    )
    parser.add_argument(
        "--workers",
        type=int,
        default=None,
        help="chunks simulated at once, one process each; the files do not depend on it "
        "(default: one per CPU on a CPU backend, here "
        f"{os.cpu_count() or 1}; 1 on an accelerator, where processes would compete for "
        "its memory; one per CPU with --ray-address local, whose tasks get no GPU)",
    )
    parser.add_argument(
        "--ray-address",
        default=None,
        metavar="ADDRESS",
        help="simulate the chunks as Ray tasks (needs the ray extra: pip install "
        "'inverse-games[ray]'): 'local' starts a Ray on this machine with --workers CPUs, "
        "'auto' joins the cluster this machine belongs to, ray://HOST:PORT a remote one; "
        "this process writes every shard, and the files are the same as without Ray",
    )
    parser.add_argument(
        "--frames",
        action="store_true",
        help="also render a top-down camera frame of every state (needs pip install "
        "'inverse-games[render]'); resumable, and a dataset generated without frames gets "
        "them added",
    )
    parser.add_argument(
        "--frame-size",
        type=int,
        default=None,
        help="frame size in pixels with --frames (default: 96)",
    )
    parser.add_argument(
        "--cue",
        choices=("none", "colour", "type"),
        default="none",
        help="the opponent's visual intent cue (intersection): 'colour', a blue car turns "
        "left and a red car goes straight (50/50); 'type', 20%% are trucks, which never "
        "turn left, and cars turn left or go straight 50/50; 'none' (default), no cue",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def _check(args: argparse.Namespace) -> None:
    """One-line errors naming the argument, before anything is simulated."""
    if args.episodes < 1:
        raise ValueError(f"--episodes must be >= 1, got {args.episodes}")
    if args.chunk is not None and args.chunk < 1:
        raise ValueError(f"--chunk must be >= 1, got {args.chunk}")
    if args.workers is not None and args.workers < 1:
        raise ValueError(f"--workers must be >= 1, got {args.workers}")
    if not 0 <= args.val_fraction < 1:
        raise ValueError(f"--val-fraction must lie in [0, 1), got {args.val_fraction}")
    if args.noise is not None and not args.noise >= 0:
        raise ValueError(f"--noise must be >= 0, got {args.noise}")
    if args.ray_address is not None:
        if not args.ray_address.strip():
            raise ValueError("--ray-address: give 'local', 'auto' or ray://HOST:PORT")
        if importlib.util.find_spec("ray") is None:
            raise ValueError(
                "--ray-address needs Ray, which is not installed here: "
                "pip install 'inverse-games[ray]'"
            )
    _check_frames(args)
    if args.cue != "none" and args.scenario != "intersection":
        raise ValueError(f"--cue is an option of the intersection, not of {args.scenario!r}")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ValueError(
            f"--out {out}: exists and is not a folder (name a new or a dataset folder)"
        )
    for parent in out.parents:
        if parent.exists():
            if not parent.is_dir():
                raise ValueError(f"--out {out}: {parent} is not a folder")
            break


def _check_frames(args: argparse.Namespace) -> None:
    """`--frames` and `--frame-size`, before anything is simulated (the frames are drawn
    after the shards: a scenario without a renderer would fail only then)."""
    if args.frame_size is not None and not args.frames:
        raise ValueError("--frame-size is a setting of --frames; add --frames")
    if not args.frames:
        return
    if args.frame_size is not None and not 16 <= args.frame_size <= 1024:
        raise ValueError(f"--frame-size must lie in 16..1024 pixels, got {args.frame_size}")
    from ..data._frames import require_renderer

    require_renderer(SCENARIOS[args.scenario]())
    if importlib.util.find_spec("pygame") is None:
        raise ValueError("--frames needs pygame-ce: pip install 'inverse-games[render]'")


def run(args: argparse.Namespace) -> int:
    _check(args)
    import jax

    jax.config.update("jax_enable_x64", True)
    from ..data import FrameConfig, generate_dataset, load_dataset

    options = {"cue": args.cue} if args.cue != "none" else {}
    scenario = SCENARIOS[args.scenario](**options)
    workers = args.workers
    if workers is None:
        # Ray's tasks get no GPU (they run on CPU whatever this process uses).
        on_cpu = jax.default_backend() == "cpu" or args.ray_address is not None
        workers = (os.cpu_count() or 1) if on_cpu else 1
    out = generate_dataset(
        scenario,
        args.out,
        episodes=args.episodes,
        seed=args.seed,
        chunk=args.chunk,
        observation_noise=args.noise,
        val_fraction=args.val_fraction,
        progress=not args.quiet,
        workers=workers,
        ray_address=args.ray_address,
        frames=FrameConfig(size=args.frame_size or 96) if args.frames else None,
    )
    summary = load_dataset(out).summary()
    print(", ".join(f"{k}={v}" for k, v in summary.items()))
    return 0
