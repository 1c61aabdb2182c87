"""`inverse-games refit`: amortised EM on a trained run's belief (resumable)."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--run",
        dest="run_dir",
        metavar="RUN",
        required=True,
        help="run folder (`inverse-games train`)",
    )
    parser.add_argument(
        "--data", required=True, help="dataset folder of the run's scenario (its training split)"
    )
    parser.add_argument(
        "--rounds",
        type=int,
        default=4,
        help="EM rounds in all (default: 4; about 5 min each "
        "for 10,000 intersection windows on 2 cores)",
    )
    parser.add_argument(
        "--steps", type=int, default=3000, help="encoder steps per round (default: 3000)"
    )
    parser.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")
    parser.add_argument("--quiet", action="store_true", help="no progress lines")


def run(args: argparse.Namespace) -> int:
    import jax

    jax.config.update("jax_enable_x64", True)
    from ..inference import load_run, refit_run
    from ._train import plot_prior

    info = refit_run(
        args.run_dir,
        args.data,
        rounds=args.rounds,
        steps=args.steps,
        seed=args.seed,
        progress=not args.quiet,
    )
    out = Path(args.run_dir)
    plot_prior(load_run(out), out / "prior.png")
    rounds = info["refit"]["rounds"]
    print(
        f"{out}: {len(rounds)} refit rounds, prior weights "
        f"{[round(w, 3) for w in rounds[-1]['prior_weights']]}; the run's model is now "
        f"{info['model']['file']}; prior.png"
    )
    return 0
