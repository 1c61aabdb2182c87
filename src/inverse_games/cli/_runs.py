"""How a command names a trained run: a run folder, or `pretrained:NAME` for a run
shipped with the package (`inverse_games.inference.pretrained`). Every command that
takes `--run` opens it here, so that every command accepts the same names."""

from __future__ import annotations

import shutil
from pathlib import Path

PRETRAINED_PREFIX = "pretrained:"
RUN_HELP = (
    "run folder (`inverse-games train`), or pretrained:NAME for a run shipped with the "
    "package (pretrained:intersection, ...)"
)


def pretrained_name(spec: str) -> str | None:
    """`NAME` of `pretrained:NAME`; `None` for a run folder."""
    if spec.startswith(PRETRAINED_PREFIX):
        return spec[len(PRETRAINED_PREFIX) :]
    return None


def open_run(spec: str):
    """The `TrainedRun` that `spec` (a `--run` argument) names."""
    from ..inference import load_run, pretrained

    name = pretrained_name(spec)
    return load_run(spec) if name is None else pretrained(name)


def output_folder(spec: str) -> Path:
    """Where a command writes its figures by default: the run folder itself, or the
    working folder for a pretrained run (whose folder is part of the installed package)."""
    return Path(spec) if pretrained_name(spec) is None else Path(".")


def writable_run(spec: str, out: str | None) -> Path:
    """The folder of a run that a command rewrites (`refit`): `spec` itself, or with
    `out` a copy of it there (made once: a folder that already holds the copy is
    resumed). A pretrained run is read-only, so it needs `out`."""
    if out is None:
        if pretrained_name(spec) is not None:
            raise ValueError(
                f"--run {spec}: a pretrained run is part of the package and is not "
                "rewritten; add --out FOLDER to work on a copy of it there"
            )
        return Path(spec)
    target = Path(out)
    if (target / "run.json").is_file():
        return target  # the copy made by an earlier call
    if target.exists() and (not target.is_dir() or any(target.iterdir())):
        raise ValueError(f"--out {target}: exists and holds no run; name a new folder")
    source = open_run(spec).folder  # checks that `spec` is a run before anything is copied
    # Copied beside the target and renamed: an interrupted copy is never taken for a run.
    partial = target.with_name(target.name + ".partial")
    shutil.rmtree(partial, ignore_errors=True)
    shutil.copytree(source, partial)
    if target.exists():
        target.rmdir()  # empty (checked above)
    partial.rename(target)
    return target
