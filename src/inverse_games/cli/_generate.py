"""`inverse-games generate`: simulate an interaction dataset (resumable)."""

from __future__ import annotations

import argparse
import os

from ..scenarios import SCENARIOS


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", choices=sorted(SCENARIOS), default="intersection")
    parser.add_argument("--episodes", type=int, default=700)
    parser.add_argument("--out", required=True, help="dataset folder (created; resumed if present)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--chunk",
        type=int,
        default=None,
        help="episodes per shard, simulated in lockstep (default: balanced, at most 400)",
    )
    parser.add_argument(
        "--noise", type=float, default=0.0, help="std of Gaussian observation noise (default 0)"
    )
    parser.add_argument("--val-fraction", type=float, default=0.2)
    parser.add_argument(
        "--workers",
        type=int,
        default=None,
        help="chunks simulated at once, one process each (default: one per CPU on a CPU "
        "backend; 1 on an accelerator, where processes would compete for its memory)",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    import jax

    jax.config.update("jax_enable_x64", True)
    from ..data import generate_dataset, load_dataset

    scenario = SCENARIOS[args.scenario]()
    workers = args.workers
    if workers is None:
        workers = (os.cpu_count() or 1) if jax.default_backend() == "cpu" else 1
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
    )
    summary = load_dataset(out).summary()
    print(", ".join(f"{k}={v}" for k, v in summary.items()))
    return 0
