"""`inverse-games refit`: amortised EM on a trained run's belief (resumable)."""

from __future__ import annotations

import argparse

from ._runs import RUN_HELP, open_run, writable_run


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--run",
        dest="run_dir",
        metavar="RUN",
        required=True,
        help=RUN_HELP,
    )
    parser.add_argument(
        "--out",
        default=None,
        help="refit a copy of RUN in this folder, made on the first call (needed for "
        "pretrained:NAME, which is not rewritten; default: RUN itself, in place)",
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
    for flag, value, low in (("--rounds", args.rounds, 1), ("--steps", args.steps, 1)):
        if value < low:
            raise ValueError(f"{flag} must be >= {low}, got {value}")
    if args.seed < 0:
        raise ValueError(f"--seed must be >= 0, got {args.seed}")
    import jax

    jax.config.update("jax_enable_x64", True)
    from ..inference import load_run, refit_run
    from ._train import plot_prior

    if args.out is not None:  # a copy is made: not of a run that refit refuses
        method = open_run(args.run_dir).train_config.method
        if method == "episodes":
            raise ValueError(
                f"--run {args.run_dir}: trained by episodes, whose prior is deconvolved "
                "from whole episodes; refit (EM over single windows) refits runs trained "
                "by the ELBO ([train] method = 'elbo')"
            )
    out = writable_run(args.run_dir, args.out)
    info = refit_run(
        out,
        args.data,
        rounds=args.rounds,
        steps=args.steps,
        seed=args.seed,
        progress=not args.quiet,
    ).info
    plot_prior(load_run(out), out / "prior.png")
    rounds = info["refit"]["rounds"]
    print(
        f"{out}: {len(rounds)} refit rounds, prior weights "
        f"{[round(w, 3) for w in rounds[-1]['prior_weights']]}; the run's model is now "
        f"{info['model']['file']}; prior.png"
    )
    return 0
