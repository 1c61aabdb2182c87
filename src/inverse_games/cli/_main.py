"""`inverse-games` entry point: sub-commands parse arguments and call library code."""

from __future__ import annotations

import argparse
import sys

from .._compile_cache import ENV, disable_compile_cache, enable_compile_cache
from .._devices import use_all_cores
from .._parallel import TaskError
from . import _demo, _evaluate, _generate, _posterior, _refit, _show, _train
from ._options import SuggestingParser


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="inverse-games",
        description="Bayesian inverse games: solve, learn and plan with game-theoretic models.",
    )
    # Every command's parser suggests the closest flag for a misspelt one.
    sub = parser.add_subparsers(dest="command", required=True, parser_class=SuggestingParser)
    # Every command takes the cache options (after its name, like its other options).
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument(
        "--no-compile-cache",
        action="store_true",
        help="do not load or keep compiled programs on disk (default: kept in "
        f"~/.cache/inverse-games/jax, or ${ENV}; a second run then starts at once)",
    )
    demo = sub.add_parser(
        "demo", parents=[common], help="solve the paper's intersection game and draw it"
    )
    _demo.add_arguments(demo)
    demo.set_defaults(run=_demo.run)
    gen = sub.add_parser(
        "generate",
        parents=[common],
        help="simulate an interaction dataset (resumable)",
        description="Simulate ground-truth episodes and write a dataset folder. Every shard "
        "is recorded in the manifest as soon as it is written; after Ctrl-C (which stops at "
        "once) or a crash the same command resumes, re-simulating only unfinished chunks.",
    )
    _generate.add_arguments(gen)
    gen.set_defaults(run=_generate.run)
    show = sub.add_parser("show", parents=[common], help="print a dataset's manifest and draw it")
    _show.add_arguments(show)
    show.set_defaults(run=_show.run)
    tr = sub.add_parser(
        "train",
        parents=[common],
        help="train a structured VAE on a dataset (resumable)",
        description="Fit the structured VAE (encoder, decoder, game solver in the likelihood) "
        "to a dataset's unlabelled windows. A checkpoint is written after every epoch and at "
        "Ctrl-C; the same command resumes exactly where it stopped.",
    )
    _train.add_arguments(tr)
    tr.set_defaults(run=_train.run)
    rf = sub.add_parser(
        "refit",
        parents=[common],
        help="refit a trained run's prior and encoder by amortised EM (resumable)",
        description="Amortised EM on a trained run: each round simulates one window per "
        "training window from the learned prior, fits the encoder to recover their latents "
        "(no gradient through the solver) and moment-matches the prior to the encoder's "
        "posteriors of the real windows. The model is written after every round; the same "
        "command resumes, and more --rounds continue.",
    )
    _refit.add_arguments(rf)
    rf.set_defaults(run=_refit.run)
    post = sub.add_parser(
        "posterior", parents=[common], help="plot a trained run's posterior along one episode"
    )
    _posterior.add_arguments(post)
    post.set_defaults(run=_posterior.run)
    ev = sub.add_parser(
        "evaluate",
        parents=[common],
        help="Monte Carlo study of the planners with a trained belief (resumable)",
        description="Run GT, B-PinE, B-MAP, R-MLE, BP-MLE and St-BP on the same randomised "
        "trials and report collision rates (Wilson intervals), costs relative to GT and "
        "figures. Every chunk of trials is recorded as soon as it is done; after Ctrl-C or "
        "a crash the same command resumes with the chunks left.",
    )
    _evaluate.add_arguments(ev)
    ev.set_defaults(run=_evaluate.run)
    return parser


_RESUME = {
    "generate": "; the shards written so far are kept: run the same command again to resume",
    "train": "; a checkpoint was written: run the same command again to resume",
    "refit": "; the rounds finished are kept: run the same command again to resume",
    "evaluate": "; finished chunks are kept: run the same command again to resume",
}


def _use_all_cores() -> None:
    # One CPU device per core ($INVERSE_GAMES_CPU_DEVICES overrides): training splits its
    # solves over them. main() called from a Python process that has already run JAX
    # keeps that process's devices.
    try:
        use_all_cores()
    except RuntimeError:
        pass


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    # Before anything compiles: a process that has compiled keeps its setting.
    if args.no_compile_cache:
        disable_compile_cache()
    else:
        enable_compile_cache()
    try:
        _use_all_cores()
        return int(args.run(args) or 0)
    except KeyboardInterrupt:
        print(
            f"inverse-games {args.command}: interrupted{_RESUME.get(args.command, '')}",
            file=sys.stderr,
        )
        return 130
    except (ValueError, OSError) as err:
        print(f"inverse-games {args.command}: error: {err}", file=sys.stderr)
        return 2
    except TaskError as err:  # a work unit failed in a worker (its traceback is the cause)
        print(f"inverse-games {args.command}: error: {err}", file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
