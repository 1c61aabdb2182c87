"""On-disk dataset format (version 1): a folder with `manifest.json` and npz shards.

    manifest.json   {"format": "inverse-games-dataset", "version": 1, "scenario": {...},
                     "seed", "episodes", "steps", "window", "stride", "chunk",
                     "observation_noise", "val_episodes": [...], "complete": bool,
                     "library_version", "extra_window_arrays": [...],
                     "shards": [{"file", "episodes": [start, stop], "windows", "sha256",
                                 "solve_failures"}],
                     "frames": {...}, "features": {...} (once added: `_frames`, `_features`)}
                    read back checked key by key (`_manifest`; unknown keys are refused)
    shard-00000.npz one chunk of episodes, plain `np.savez` arrays (no pickle):
        per episode: episode, states (n, S+1, nx), controls (n, S, nu), params (n, P),
                     failures (n, S), truth (n, d)
        per window:  window_episode (W,), window_start (W,), initial_states (W, nx),
                     observations (W, window*k), window_truth (W, d)

Further per-window arrays (image frames, vision features) can be added to shards under
new names and listed in `manifest["extra_window_arrays"]` without a format change; the
loader keeps whatever it finds. Shards are written to a temporary name and renamed, and
their SHA-256 is in the manifest, so a truncated or corrupt file is detected by name, and
running the same generation again re-simulates exactly the missing or damaged shards.
Temporary files (`.shard-*.tmp-*`) of an interrupted run are never read and are removed
by the next run.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np

from .._io import atomic_path
from .._io import sha256_file as sha256

FORMAT = "inverse-games-dataset"
VERSION = 1
MANIFEST = "manifest.json"
# How a damaged or unfinished dataset is repaired: the resume re-simulates exactly the
# shards that are missing or fail their checksum.
REPAIR = (
    "run the same `inverse-games generate` command (or `generate_dataset` call) again to repair it"
)
EPISODE_ARRAYS = ("episode", "states", "controls", "params", "failures", "truth")
WINDOW_ARRAYS = ("window_episode", "window_start", "initial_states", "observations", "window_truth")


class DatasetError(ValueError):
    """A dataset folder is missing, incomplete, corrupt or of another format version."""


def shard_name(index: int) -> str:
    return f"shard-{index:05d}.npz"


def whole_files(folder: Path, files: dict[str, dict]) -> dict[str, dict]:
    """The entries `{name: {"file", "sha256", ...}}` whose file exists with its checksum
    (a side file of a shard, such as its frames, that a resumed run keeps)."""
    return {
        name: e
        for name, e in files.items()
        if (folder / e["file"]).is_file() and sha256(folder / e["file"]) == e["sha256"]
    }


def write_shard(path: Path, arrays: dict[str, np.ndarray]) -> str:
    """Write one shard atomically; return its SHA-256."""
    missing = [k for k in EPISODE_ARRAYS + WINDOW_ARRAYS if k not in arrays]
    if missing:
        raise ValueError(f"write_shard: missing arrays {missing}")
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            np.savez(f, **{k: np.asarray(v) for k, v in arrays.items()})
        digest = sha256(tmp)
    return digest


def write_manifest(folder: Path, manifest: dict) -> None:
    with atomic_path(folder / MANIFEST) as tmp:
        tmp.write_text(json.dumps(manifest, indent=2, sort_keys=True))


def read_manifest(folder: str | Path) -> dict:
    """The manifest of a dataset folder, checked key by key (`_manifest.check_manifest`):
    a missing, unknown (misspelt) or ill-typed key is a `DatasetError` naming it."""
    folder = Path(folder)
    path = folder / MANIFEST
    if not folder.is_dir():
        raise DatasetError(f"{folder}: no such dataset folder")
    if not path.is_file():
        raise DatasetError(f"{path}: missing manifest (not a dataset folder?)")
    try:
        manifest = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise DatasetError(f"{path}: corrupt manifest ({err})") from None
    from ._manifest import check_manifest  # it imports this module

    return check_manifest(manifest, path)


def load_shard(folder: Path, entry: dict, *, verify: bool = True) -> dict[str, np.ndarray]:
    """Load one shard listed in the manifest, checking it is whole and sane."""
    path = folder / entry["file"]
    if not path.is_file():
        raise DatasetError(f"{path}: shard listed in the manifest is missing; {REPAIR}")
    if verify and sha256(path) != entry["sha256"]:
        raise DatasetError(
            f"{path}: checksum mismatch (truncated or modified file); {REPAIR} (only the "
            "damaged shards are simulated again)"
        )
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except (ValueError, OSError, EOFError, zipfile.BadZipFile) as err:
        raise DatasetError(f"{path}: unreadable shard ({err})") from None
    missing = [k for k in EPISODE_ARRAYS + WINDOW_ARRAYS if k not in arrays]
    if missing:
        raise DatasetError(f"{path}: shard lacks arrays {missing}")
    start, stop = entry["episodes"]
    if arrays["states"].shape[0] != stop - start:
        raise DatasetError(
            f"{path}: holds {arrays['states'].shape[0]} episodes, manifest says {stop - start}"
        )
    if arrays["observations"].shape[0] != entry["windows"]:
        raise DatasetError(
            f"{path}: holds {arrays['observations'].shape[0]} windows, manifest says "
            f"{entry['windows']}"
        )
    for name in ("observations", "initial_states", "states"):
        bad = ~np.isfinite(arrays[name])
        if bad.any():
            row = int(np.nonzero(bad.reshape(bad.shape[0], -1).any(axis=1))[0][0])
            raise DatasetError(f"{path}: NaN or inf in {name!r} (first at row {row})")
    return arrays
