"""Checking a dataset manifest key by key (`check_manifest`, called by `read_manifest`).

Every key the writers produce is known here (`generate_dataset`, `_write_chunk`,
`add_frames`, `add_features`): an unknown key is refused, named, with the known key it
probably misspells; a required key must be present; and every key present must hold a
value of its type. A problem is a `DatasetError` naming the manifest file and the key
(with the shard's index and file for a shard entry), never a `KeyError` later on.
"""

from __future__ import annotations

import difflib
import math
import re
from pathlib import Path

from ._format import FORMAT, VERSION, WINDOW_ARRAYS, DatasetError

# Top-level keys: what `generate_dataset` writes, and the side entries added later.
REQUIRED = (
    "format",
    "version",
    "scenario",
    "seed",
    "episodes",
    "steps",
    "window",
    "val_episodes",
    "shards",
    "complete",
)
OPTIONAL = (
    "stride",
    "chunk",
    "observation_noise",
    "library_version",
    "extra_window_arrays",
    "frames",  # `add_frames`
    "features",  # `add_features`
)
# A shard entry (`_write_chunk`); `solve_failures` was not always recorded.
SHARD_REQUIRED = ("file", "episodes", "windows", "sha256")
SHARD_OPTIONAL = ("solve_failures",)
# The `frames` entry: how they were rendered (`add_frames`), and each shard's file.
FRAME_SETTINGS = ("renderer", "cue", "size", "nuisance")
NUISANCE_FIELDS = (
    "brightness",
    "tint",
    "camera_shift",
    "camera_rotation",
    "texture",
    "pixel_noise",
)
FRAME_SIZES = (16, 1024)
# A `features` entry per backbone key; the key names its files, so it is a plain name.
FEATURE_KEY = re.compile(r"[A-Za-z0-9@+._-]+")
FEATURE_KEYS = ("dim", "frames", "files")
FILE_KEYS = ("file", "sha256")
_SHA256 = re.compile(r"[0-9a-f]{64}")


class _Checker:
    """Raises `DatasetError`s that start with the manifest's path."""

    def __init__(self, path: Path):
        self.path = path

    def fail(self, message: str):
        raise DatasetError(f"{self.path}: {message}")

    def keys(self, entry, place: str, required, optional=()) -> dict:
        """`entry` is a dict with every `required` key and no key outside `required` and
        `optional`; unknown keys are named first (a misspelling is also a missing key)."""
        if not isinstance(entry, dict):
            self.fail(f"{place} must be an object, got {_show(entry)}")
        known = (*required, *optional)
        for key in entry:
            if key not in known:
                close = difflib.get_close_matches(str(key), known, n=1)
                hint = f"did you mean {close[0]!r}?" if close else f"known keys: {sorted(known)}"
                self.fail(f"{place} has an unknown key {key!r} ({hint})")
        for key in required:
            if key not in entry:
                self.fail(f"{place} lacks the key {key!r}")
        return entry

    def value(self, entry: dict, key: str, place: str, ok: bool, expected: str) -> None:
        if not ok:
            self.fail(f"{place} key {key!r} must be {expected}, got {_show(entry[key])}")

    def integer(self, entry: dict, key: str, place: str, low: int = 0, high=None) -> None:
        value = entry[key]
        in_range = _is_int(value) and value >= low and (high is None or value <= high)
        limits = f">= {low}" if high is None else f"in {low}..{high}"
        self.value(entry, key, place, in_range, f"an integer {limits}")

    def number(self, entry: dict, key: str, place: str) -> None:
        value = entry[key]
        self.value(entry, key, place, _is_number(value) and value >= 0, "a finite number >= 0")

    def text(self, entry: dict, key: str, place: str) -> None:
        self.value(entry, key, place, isinstance(entry[key], str) and entry[key] != "", "a string")

    def file_name(self, entry: dict, key: str, place: str) -> None:
        value = entry[key]
        plain = isinstance(value, str) and _is_plain_name(value)
        self.value(entry, key, place, plain, "a file name in the dataset folder")

    def digest(self, entry: dict, key: str, place: str) -> None:
        value = entry[key]
        hexa = isinstance(value, str) and _SHA256.fullmatch(value) is not None
        self.value(entry, key, place, hexa, "a SHA-256 digest (64 lowercase hex digits)")


def check_manifest(manifest, path: Path) -> dict:
    """`manifest` (as parsed from `path`) if it is a well-formed version-1 manifest;
    otherwise a `DatasetError` naming the first bad key."""
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        raise DatasetError(f"{path}: not an {FORMAT} manifest")
    version = manifest.get("version")
    if not _is_int(version) or version != VERSION:
        raise DatasetError(
            f"{path}: format version {version!r}, this library reads version {VERSION}"
        )
    c = _Checker(path)
    place = "the manifest"
    c.keys(manifest, place, REQUIRED, OPTIONAL)
    _check_scenario(c, manifest["scenario"])
    c.integer(manifest, "seed", place)
    for key in ("episodes", "steps", "window"):
        c.integer(manifest, key, place, low=1)
    c.value(
        manifest,
        "window",
        place,
        manifest["window"] <= manifest["steps"],
        f"at most the steps ({manifest['steps']})",
    )
    for key in ("stride", "chunk"):
        if key in manifest:
            c.integer(manifest, key, place, low=1)
    if "observation_noise" in manifest:
        c.number(manifest, "observation_noise", place)
    if "library_version" in manifest:
        c.text(manifest, "library_version", place)
    episodes = manifest["episodes"]
    val = manifest["val_episodes"]
    c.value(
        manifest,
        "val_episodes",
        place,
        isinstance(val, list)
        and all(_is_int(e) and 0 <= e < episodes for e in val)
        and len(set(val)) == len(val),
        f"a list of distinct episode indices in 0..{episodes - 1}",
    )
    if "extra_window_arrays" in manifest:
        extra = manifest["extra_window_arrays"]
        c.value(
            manifest,
            "extra_window_arrays",
            place,
            isinstance(extra, list)
            and all(isinstance(a, str) and a and a not in WINDOW_ARRAYS for a in extra)
            and len(set(extra)) == len(extra),
            f"a list of distinct array names other than {list(WINDOW_ARRAYS)}",
        )
    c.value(manifest, "complete", place, isinstance(manifest["complete"], bool), "true or false")
    _check_shards(c, manifest["shards"], episodes)
    if "frames" in manifest:
        _check_frame_settings(c, manifest["frames"], "the manifest's 'frames' entry", files=True)
    if "features" in manifest:
        _check_features(c, manifest["features"])
    return manifest


def _check_scenario(c: _Checker, scenario) -> None:
    place = "the manifest's 'scenario' entry"
    c.keys(scenario, place, ("name",), ("config",))
    c.text(scenario, "name", place)
    if "config" in scenario:
        c.value(scenario, "config", place, isinstance(scenario["config"], dict), "an object")


def _check_shards(c: _Checker, shards, episodes: int) -> None:
    if not isinstance(shards, list):
        c.fail(f"the manifest key 'shards' must be a list, got {_show(shards)}")
    seen: dict[str, int] = {}
    for i, entry in enumerate(shards):
        file = entry.get("file") if isinstance(entry, dict) else None
        place = f"shards[{i}]" + (f" ({file})" if isinstance(file, str) else "")
        c.keys(entry, place, SHARD_REQUIRED, SHARD_OPTIONAL)
        c.file_name(entry, "file", place)
        if file in seen:
            c.fail(f"{place} key 'file' repeats the file of shards[{seen[file]}]")
        seen[file] = i
        span = entry["episodes"]
        c.value(
            entry,
            "episodes",
            place,
            isinstance(span, list)
            and len(span) == 2
            and all(_is_int(e) for e in span)
            and 0 <= span[0] < span[1] <= episodes,
            f"[start, stop] with 0 <= start < stop <= {episodes} (the manifest's episodes)",
        )
        c.integer(entry, "windows", place)
        c.digest(entry, "sha256", place)
        if "solve_failures" in entry:
            c.integer(entry, "solve_failures", place)


def _check_frame_settings(c: _Checker, entry, place: str, *, files: bool) -> None:
    """The settings `add_frames` records (`renderer`, `cue`, `size`, `nuisance`), with
    the `files` map in the manifest's own entry (`files=True`)."""
    c.keys(entry, place, FRAME_SETTINGS + (("files",) if files else ()))
    c.text(entry, "renderer", place)
    c.text(entry, "cue", place)
    c.integer(entry, "size", place, *FRAME_SIZES)
    nuisance = entry["nuisance"]
    inner = f"{place} key 'nuisance'"
    c.keys(nuisance, inner, (), NUISANCE_FIELDS)  # a field added later takes its default
    for key, value in nuisance.items():
        if key == "brightness":
            ok = (
                isinstance(value, list)
                and len(value) == 2
                and all(_is_number(v) for v in value)
                and 0 < value[0] <= value[1]
            )
            c.value(nuisance, key, inner, ok, "[low, high] with 0 < low <= high")
        elif key == "texture":
            c.value(nuisance, key, inner, isinstance(value, bool), "true or false")
        else:
            c.number(nuisance, key, inner)
    if files:
        _check_files(c, entry["files"], place)


def _check_features(c: _Checker, store) -> None:
    if not isinstance(store, dict):
        c.fail(f"the manifest key 'features' must be an object, got {_show(store)}")
    for key, entry in store.items():
        place = f"the manifest's 'features' entry {key!r}"
        if not FEATURE_KEY.fullmatch(key):
            c.fail(f"{place}: a backbone key must be letters, digits and @+._- only")
        c.keys(entry, place, FEATURE_KEYS)
        c.integer(entry, "dim", place, low=1)
        if entry["frames"] != {}:  # the frames' settings, or {} for features made without
            _check_frame_settings(c, entry["frames"], f"{place} key 'frames'", files=False)
        _check_files(c, entry["files"], place)


def _check_files(c: _Checker, files, place: str) -> None:
    """A side entry's `files` map: shard file -> `{"file", "sha256"}`."""
    if not isinstance(files, dict):
        c.fail(f"{place} key 'files' must be an object, got {_show(files)}")
    for shard, entry in files.items():
        inner = f"{place} key 'files' entry {shard!r}"
        if not _is_plain_name(shard):
            c.fail(f"{inner}: the key must be a shard's file name")
        c.keys(entry, inner, FILE_KEYS)
        c.file_name(entry, "file", inner)
        c.digest(entry, "sha256", inner)


def _is_int(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value) -> bool:
    return (_is_int(value) or isinstance(value, float)) and math.isfinite(value)


def _is_plain_name(name: str) -> bool:
    """A file directly in the dataset folder: no separator, not `.`, `..` or hidden."""
    return bool(name) and not name.startswith(".") and "/" not in name and "\\" not in name


def _show(value) -> str:
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."
