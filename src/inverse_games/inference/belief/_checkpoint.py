"""A training run on disk: resumable checkpoints and the trained model (no pickle).

    RUN/run.json                 format, version, scenario, dataset fingerprint, config,
                                 sizes, progress (epoch, step), history, the files below
                                 with their SHA-256
    RUN/checkpoint-EEEEE-SSSSS.eqx  model, optimiser state, warm-start caches
    RUN/model-EEEEE.eqx          the model of the best validation epoch (for inference)
    RUN/metrics.jsonl            one line per epoch (also in run.json)
    RUN/learning_curve.png

Leaves are written with `equinox.tree_serialise_leaves` (numpy's `.npy` records, never
pickle) into a file with a new name, then `run.json` is replaced atomically, then the old
checkpoint is removed: whatever moment a run is killed, `run.json` names a complete
checkpoint whose checksum it holds.
"""

from __future__ import annotations

import json
from pathlib import Path

import equinox as eqx
import jax

from ..._io import atomic_path
from ..._io import sha256_file as sha256

FORMAT = "inverse-games-run"
VERSION = 2
# Version 1 (before latent mixtures, segmented predictions and the model's own noise)
# stored a tuple of networks; its one shipped run was re-saved as version 2.
READABLE = (2,)
RUN_FILE = "run.json"


class RunError(ValueError):
    """A run folder that is missing, corrupt, of another format, or does not match the
    model, configuration or dataset it is used with."""


def write_leaves(path: Path, tree) -> str:
    """Serialise a pytree's array leaves atomically; return the file's SHA-256."""
    with atomic_path(path) as tmp:
        eqx.tree_serialise_leaves(tmp, tree)
        digest = sha256(tmp)
    return digest


def _describe(tree) -> list[tuple[tuple[int, ...], str]]:
    leaves = [x for x in jax.tree_util.tree_leaves(tree) if hasattr(x, "shape")]
    return [(tuple(x.shape), str(x.dtype)) for x in leaves]


def read_leaves(path: Path, like, *, digest: str | None, what: str):
    """Load leaves into the structure of `like`, checking the checksum and that every
    leaf has the template's shape (a file of another architecture is refused by name)."""
    if not path.is_file():
        raise RunError(f"{path}: {what} file is missing")
    if digest is not None and sha256(path) != digest:
        raise RunError(f"{path}: checksum mismatch ({what} file truncated or modified)")
    try:
        tree = eqx.tree_deserialise_leaves(path, like)
    except RuntimeError as err:  # equinox: a leaf of another shape or type
        raise RunError(
            f"{path}: {what} of another architecture than the configuration describes ({err})"
        ) from None
    except (ValueError, OSError, EOFError) as err:
        raise RunError(f"{path}: unreadable {what} file ({err})") from None
    got, want = _describe(tree), _describe(like)
    if got != want:
        raise RunError(
            f"{path}: {what} of another architecture than the configuration describes "
            f"(leaves {got} in the file, {want} expected)"
        )
    return tree


def read_run(folder: str | Path) -> dict:
    """Read and check `run.json` of a run folder."""
    folder = Path(folder)
    path = folder / RUN_FILE
    if not folder.is_dir():
        raise RunError(f"{folder}: no such run folder")
    if not path.is_file():
        raise RunError(f"{path}: missing (not a training run folder, or training never wrote one)")
    try:
        run = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise RunError(f"{path}: corrupt run file ({err})") from None
    if not isinstance(run, dict) or run.get("format") != FORMAT:
        raise RunError(f"{path}: not an {FORMAT} file")
    if run.get("version") not in READABLE:
        raise RunError(
            f"{path}: run format version {run.get('version')!r}, this library reads "
            f"{list(READABLE)}"
        )
    for key in ("scenario", "dataset", "config", "sizes", "epoch", "step", "history"):
        if key not in run:
            raise RunError(f"{path}: run file lacks {key!r}")
    return run


def write_run(folder: Path, run: dict) -> None:
    with atomic_path(folder / RUN_FILE) as tmp:
        tmp.write_text(json.dumps(run, indent=1, sort_keys=True))


def write_metrics(folder: Path, history: list[dict]) -> None:
    """`metrics.jsonl`, rewritten from the history (so it always matches run.json)."""
    with atomic_path(folder / "metrics.jsonl") as tmp:
        tmp.write_text("".join(json.dumps(h, sort_keys=True) + "\n" for h in history))


def save_checkpoint(folder: Path, run: dict, state) -> dict:
    """Write `state` as a new checkpoint, point `run.json` at it, drop the old one.
    Returns the updated run dictionary."""
    name = f"checkpoint-{run['epoch']:05d}-{run['step']:05d}.eqx"
    digest = write_leaves(folder / name, state)
    old = run.get("checkpoint", {}).get("file")
    run = dict(run, checkpoint={"file": name, "sha256": digest})
    write_run(folder, run)
    if old and old != name and (folder / old).exists():
        (folder / old).unlink()
    write_metrics(folder, run["history"])
    return run
