"""Visual features of a dataset's frames, cached beside them (`add_features`).

A frozen backbone maps every frame to a feature vector once; training and evaluation
then read `features-<key>-CCCCC.npz` files instead of running the network again:

    features (n, S + 1, dim) float32   one per frame (state) of each episode
    episode  (n,)

The manifest's `"features"` entry holds, per backbone key (its `name`, for example
`efficientnet-lite0`), the feature size, the frame settings the features were computed
from, and each file's SHA-256. The arrays are written as computed and read back bit for
bit; a missing or damaged file is computed again by the same call, and features of
frames made with other settings are refused.

A backbone is any object with `name` (str), `dim` (int) and `__call__(frame)` mapping
one `(H, W, 3)` uint8 frame to `(dim,)` features under `jax.vmap`
(`inverse_games.perception.AbstractBackbone`). A `focused` one (`ObjectCrop`) is called
as `backbone(frame, centre)` with the opponent's pixel position in that frame, from the
episode's state through the frames' nominal camera (`subject_centres`).
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._io import atomic_path
from ._format import (
    DatasetError,
    load_shard,
    read_manifest,
    sha256,
    whole_files,
    write_manifest,
)
from ._frames import load_frames
from ._manifest import FEATURE_KEY

REPAIR_FEATURES = (
    "run the same add_features call (or `inverse-games train --modalities image,...` "
    "command) again to repair it"
)


def _key(backbone) -> str:
    name = getattr(backbone, "name", None)
    if not (isinstance(name, str) and FEATURE_KEY.fullmatch(name)):
        raise ValueError(f"a backbone needs a `name` of letters, digits and @+._-, got {name!r}")
    dim = getattr(backbone, "dim", None)
    if not (isinstance(dim, int) and dim >= 1):
        raise ValueError(f"backbone {name!r}: `dim` must be a positive integer, got {dim!r}")
    return name


def features_name(key: str, shard_file: str) -> str:
    return f"features-{key}-" + shard_file.removeprefix("shard-")


def compute_features(
    backbone, frames: np.ndarray, *, centres: np.ndarray | None = None, batch: int = 64
) -> np.ndarray:
    """`(N, dim)` float32 features of frames `(N, H, W, 3)` uint8, `batch` at a time (the
    last batch padded, so one compilation serves all). A `focused` backbone
    (`ObjectCrop`) also takes each frame's pixel `centres` `(N, 2)`."""
    frames = np.asarray(frames)
    if frames.ndim != 4 or frames.shape[-1] != 3 or frames.dtype != np.uint8:
        raise ValueError(
            f"compute_features: frames must be (N, H, W, 3) uint8, got {frames.shape} "
            f"{frames.dtype}"
        )
    focused = getattr(backbone, "focused", False)
    if focused != (centres is not None):
        raise ValueError(
            f"compute_features: backbone {backbone.name!r} "
            + ("needs each frame's pixel centres" if focused else "takes no centres")
        )
    if focused:
        centres = np.asarray(centres, np.float64)
        if centres.shape != (len(frames), 2) or not np.all(np.isfinite(centres)):
            raise ValueError(
                f"compute_features: centres must be ({len(frames)}, 2) finite pixel "
                f"positions, got {centres.shape}"
            )
    out = np.empty((len(frames), backbone.dim), np.float32)
    for a in range(0, len(frames), batch):
        take = np.arange(a, min(a + batch, len(frames)))
        take = np.concatenate([take, np.repeat(take[-1:], batch - len(take))])
        args = (jnp.asarray(frames[take]),)
        args += (jnp.asarray(centres[take]),) if focused else ()
        out[a : a + batch] = np.asarray(_batched(backbone, *args))[: len(out[a : a + batch])]
    return out


@eqx.filter_jit
def _batched(model, *inputs):
    return jax.vmap(model)(*inputs)


def subject_centres(manifest: dict, states: np.ndarray) -> np.ndarray:
    """`(..., 2)` pixel positions of the opponent in states `(..., nx)` through the
    dataset's nominal camera (the centres of `ObjectCrop`'s squares)."""
    from ..rendering import Camera, IntersectionRenderer

    renderer = IntersectionRenderer(camera=Camera(size=int(manifest["frames"]["size"])))
    flat = states.reshape(-1, states.shape[-1])
    return renderer.subject_pixels(flat).reshape(*states.shape[:-1], 2)


def add_features(folder: str | Path, backbone, *, batch: int = 64, progress: bool = True) -> str:
    """Compute and cache `backbone`'s features of every frame of a dataset with frames
    (shard by shard, each recorded as soon as written: resumable). Returns the key the
    features are stored under (the backbone's `name`)."""
    folder = Path(folder)
    key = _key(backbone)
    manifest = read_manifest(folder)
    frames_info = manifest.get("frames")
    if not frames_info:
        raise DatasetError(f"{folder}: the dataset has no frames; generate it with --frames")
    source = {k: v for k, v in frames_info.items() if k != "files"}
    store = manifest.setdefault("features", {})
    info = store.get(key) or {"dim": backbone.dim, "frames": source, "files": {}}
    if info["dim"] != backbone.dim or info["frames"] != source:
        raise DatasetError(
            f"{folder}: holds {key!r} features of dimension {info['dim']} computed from frames "
            f"{info['frames']}; the backbone gives {backbone.dim} from frames {source}. Use "
            "another backbone name, or remove its files and the manifest entry"
        )
    info["files"] = whole_files(folder, info["files"])
    store[key] = info
    write_manifest(folder, manifest)
    shards = sorted(manifest["shards"], key=lambda s: s["episodes"][0])
    todo = [s for s in shards if s["file"] not in info["files"]]
    from tqdm.auto import tqdm

    frames_total = sum((s["episodes"][1] - s["episodes"][0]) for s in todo) * (
        manifest["steps"] + 1
    )
    with tqdm(
        total=frames_total, desc=f"features ({key})", unit="frame", disable=not progress
    ) as bar:
        for shard in todo:
            arrays = load_frames(folder, shard, manifest)
            n, steps = arrays["frames"].shape[:2]
            flat = arrays["frames"].reshape(n * steps, *arrays["frames"].shape[2:])
            centres = None
            if getattr(backbone, "focused", False):  # the square around the opponent
                states = load_shard(folder, shard)["states"]
                centres = subject_centres(manifest, states).reshape(n * steps, 2)
            feats = compute_features(backbone, flat, centres=centres, batch=batch)
            feats = feats.reshape(n, steps, -1)
            name = features_name(key, shard["file"])
            with atomic_path(folder / name) as tmp:
                with open(tmp, "wb") as f:
                    np.savez(f, features=feats, episode=arrays["episode"])
                digest = sha256(tmp)
            info["files"][shard["file"]] = {"file": name, "sha256": digest}
            write_manifest(folder, manifest)
            bar.update(n * steps)
    return key


def load_features(
    folder: str | Path, key: str, shard: dict, manifest: dict | None = None
) -> np.ndarray:
    """`(n, S + 1, dim)` cached features of one shard, checked (presence, checksum,
    shape)."""
    folder = Path(folder)
    manifest = read_manifest(folder) if manifest is None else manifest
    info = manifest.get("features", {}).get(key)
    if info is None:
        known = sorted(manifest.get("features", {}))
        raise DatasetError(
            f"{folder}: no {key!r} features (cached: {known or 'none'}); run add_features"
        )
    frames = {k: v for k, v in (manifest.get("frames") or {}).items() if k != "files"}
    if info["frames"] and info["frames"] != frames:
        raise DatasetError(
            f"{folder}: the {key!r} features were computed from frames made with other "
            f"settings ({info['frames']}) than the dataset's frames now ({frames}); run "
            "add_features again after removing them"
        )
    entry = info["files"].get(shard["file"])
    path = folder / (entry["file"] if entry else features_name(key, shard["file"]))
    if entry is None or not path.is_file():
        raise DatasetError(f"{path}: features file is missing; {REPAIR_FEATURES}")
    if sha256(path) != entry["sha256"]:
        raise DatasetError(f"{path}: checksum mismatch (truncated or modified); {REPAIR_FEATURES}")
    try:
        with np.load(path, allow_pickle=False) as data:
            feats = data["features"]
    except (ValueError, OSError, EOFError, KeyError, zipfile.BadZipFile) as err:
        raise DatasetError(f"{path}: unreadable features file ({err})") from None
    start, stop = shard["episodes"]
    expect = (stop - start, int(manifest["steps"]) + 1, int(info["dim"]))
    if feats.shape != expect:
        raise DatasetError(f"{path}: features of shape {feats.shape}, expected {expect}")
    return feats
