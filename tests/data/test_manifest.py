"""The manifest checked key by key: every manifest the writers produce is accepted, and
each kind of damage (an unknown or misspelt key, a missing key, a value of the wrong type)
is a one-line `DatasetError` that names the manifest file and the key.

The manifests come from the hand-made dataset of `_handmade` (no simulation), with frames
(`add_frames`, 16 x 16) and features (`add_features`, a tiny backbone) added by the real
writers; the generated datasets' manifests are checked in `test_dataset.py`.
"""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest
from _handmade import make_dataset

import inverse_games.data._shards as shards_module
from inverse_games.data import DatasetError, generate_dataset, load_dataset
from inverse_games.data._format import read_manifest
from inverse_games.data._manifest import (
    FEATURE_KEYS,
    FILE_KEYS,
    FRAME_SETTINGS,
    OPTIONAL,
    REQUIRED,
    SHARD_OPTIONAL,
    SHARD_REQUIRED,
)
from inverse_games.scenarios import Intersection

SHA = "0" * 64


def _manifest(folder: Path) -> dict:
    return json.loads((folder / "manifest.json").read_text())


@pytest.fixture(scope="module")
def plain(tmp_path_factory) -> Path:
    """A complete dataset folder of three episodes in two shards, without frames."""
    return make_dataset(tmp_path_factory.mktemp("manifest") / "plain")


@pytest.fixture(scope="module")
def side(tmp_path_factory) -> Path:
    """A dataset with frames and features, as their writers leave it (not to be modified)."""
    pytest.importorskip("pygame")
    from inverse_games.data import FrameConfig, add_features, add_frames
    from inverse_games.perception import AbstractBackbone

    class Mean(AbstractBackbone):
        @property
        def name(self) -> str:
            return "mean"

        @property
        def dim(self) -> int:
            return 3

        def __call__(self, frame):
            return jnp.asarray(frame, jnp.float32).mean(axis=(0, 1))

    folder = make_dataset(tmp_path_factory.mktemp("manifest") / "side")
    add_frames(folder, FrameConfig(size=16), progress=False)
    add_features(folder, Mean(), batch=4, progress=False)
    return folder


def problem(tmp_path: Path, manifest: dict) -> str:
    """The message `read_manifest` gives for `manifest` (it must give one)."""
    folder = tmp_path / "bad"
    folder.mkdir()
    (folder / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(DatasetError) as info:
        read_manifest(folder)
    message = str(info.value)
    assert message.startswith(f"{folder / 'manifest.json'}: "), message
    assert "\n" not in message
    return message


def rename(entry: dict, old: str, new: str) -> None:
    entry[new] = entry.pop(old)


# ---- what the writers produce --------------------------------------------------------------------
def test_the_writers_manifests_are_accepted_with_the_keys_known_here(plain, side):
    assert read_manifest(plain) == _manifest(plain)
    assert set(_manifest(plain)) <= set(REQUIRED + OPTIONAL)
    m = read_manifest(side)
    assert m == _manifest(side)
    assert set(m["frames"]) == set(FRAME_SETTINGS) | {"files"}
    assert set(m["features"]["mean"]) == set(FEATURE_KEYS)
    for files in (m["frames"]["files"], m["features"]["mean"]["files"]):
        assert set(files) == {"shard-00000.npz", "shard-00001.npz"}
        assert all(set(e) == set(FILE_KEYS) for e in files.values())
    assert load_dataset(side).window_features("mean", "all").shape[1] == 3  # read as before


def _constant_chunk(scenario, settings, start, stop, progress=None) -> dict:
    """A chunk of still episodes, one window each (what `simulate_chunk` returns)."""
    n, steps, window = stop - start, settings["steps"], settings["window"]
    return {
        "episode": np.arange(start, stop),
        "states": np.zeros((n, steps + 1, 8)),
        "controls": np.zeros((n, steps, 4)),
        "params": np.zeros((n, 4)),
        "failures": np.zeros((n, steps), bool),
        "truth": np.zeros((n, 2)),
        "window_episode": np.arange(start, stop),
        "window_start": np.zeros(n, int),
        "initial_states": np.zeros((n, 8)),
        "observations": np.zeros((n, 4 * window)),
        "window_truth": np.zeros((n, 2)),
    }


def test_a_generated_manifest_has_exactly_the_keys_known_here(tmp_path, monkeypatch):
    monkeypatch.setattr(shards_module, "simulate_chunk", _constant_chunk)
    folder = generate_dataset(
        Intersection(), tmp_path / "g", episodes=5, chunk=2, steps=6, window=3, progress=False
    )
    m = read_manifest(folder)
    assert set(m) == set(REQUIRED + OPTIONAL) - {"frames", "features"}
    assert [set(s) for s in m["shards"]] == [set(SHARD_REQUIRED + SHARD_OPTIONAL)] * 3
    assert len(load_dataset(folder).windows("all")["observations"]) == 5


# ---- top-level keys ------------------------------------------------------------------------------
def _typo(old: str, new: str):
    return lambda m: rename(m, old, new)


def _set(key: str, value):
    return lambda m: m.__setitem__(key, value)


TOP_LEVEL = [
    (_typo("complete", "compelte"), "unknown key 'compelte' (did you mean 'complete'?)"),
    (_typo("stride", "strid"), "unknown key 'strid' (did you mean 'stride'?)"),
    (_typo("chunk", "chunks"), "unknown key 'chunks' (did you mean 'chunk'?)"),
    (_set("obsevation_noise", 0.1), "unknown key 'obsevation_noise' (did you mean "),
    (_set("fames", {}), "unknown key 'fames' (did you mean 'frames'?)"),
    (_set("colour", 1), "unknown key 'colour' (known keys: ['chunk', 'complete'"),
    (_set("complete", "yes"), "manifest key 'complete' must be true or false, got 'yes'"),
    (_set("complete", 1), "manifest key 'complete' must be true or false, got 1"),
    (_set("version", True), "format version True, this library reads version 1"),
    (_set("seed", "5"), "key 'seed' must be an integer >= 0, got '5'"),
    (_set("seed", -1), "key 'seed' must be an integer >= 0, got -1"),
    (_set("episodes", 0), "key 'episodes' must be an integer >= 1, got 0"),
    (_set("steps", 6.0), "key 'steps' must be an integer >= 1, got 6.0"),
    (_set("window", True), "key 'window' must be an integer >= 1, got True"),
    (_set("window", 7), "key 'window' must be at most the steps (6), got 7"),
    (_set("stride", 0), "key 'stride' must be an integer >= 1, got 0"),
    (_set("chunk", "2"), "key 'chunk' must be an integer >= 1, got '2'"),
    (_set("observation_noise", -0.1), "key 'observation_noise' must be a finite number >= 0"),
    (_set("observation_noise", "0"), "key 'observation_noise' must be a finite number >= 0"),
    (_set("library_version", 1), "key 'library_version' must be a string, got 1"),
    (_set("val_episodes", [3]), "key 'val_episodes' must be a list of distinct episode indices"),
    (_set("val_episodes", [1, 1]), "key 'val_episodes' must be a list of distinct episode"),
    (_set("val_episodes", 1), "key 'val_episodes' must be a list of distinct episode"),
    (_set("extra_window_arrays", "frames"), "key 'extra_window_arrays' must be a list"),
    (_set("extra_window_arrays", ["observations"]), "key 'extra_window_arrays' must be a list"),
    (_set("scenario", "intersection"), "'scenario' entry must be an object, got 'intersection'"),
    (lambda m: rename(m["scenario"], "name", "nmae"), "unknown key 'nmae' (did you mean 'name'?)"),
    (lambda m: m["scenario"].pop("name"), "'scenario' entry lacks the key 'name'"),
    (lambda m: m["scenario"].__setitem__("config", []), "'scenario' entry key 'config' must be"),
    (_set("shards", {}), "manifest key 'shards' must be a list, got {}"),
    (_set("frames", []), "'frames' entry must be an object, got []"),
    (_set("features", []), "manifest key 'features' must be an object, got []"),
]


@pytest.mark.parametrize("damage, expected", TOP_LEVEL, ids=[e for _, e in TOP_LEVEL])
def test_a_bad_top_level_key_is_named(plain, tmp_path, damage, expected):
    m = _manifest(plain)
    damage(m)
    message = problem(tmp_path, m)
    assert expected in message, message


@pytest.mark.parametrize("key", [k for k in REQUIRED if k not in ("format", "version")])
def test_a_missing_required_key_is_named(plain, tmp_path, key):
    m = _manifest(plain)
    del m[key]
    assert f"the manifest lacks the key {key!r}" in problem(tmp_path, m)


def test_a_bad_complete_is_not_taken_for_an_interrupted_generation(plain, tmp_path):
    folder = Path(shutil.copytree(plain, tmp_path / "copy"))
    m = _manifest(folder)
    m["complete"] = "true"
    (folder / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(DatasetError) as info:
        load_dataset(folder)
    message = str(info.value)
    assert "'complete' must be true or false, got 'true'" in message
    assert "interrupted" not in message and "incomplete" not in message


# ---- shard entries -------------------------------------------------------------------------------
def _shard(index: int, key: str, value):
    return lambda m: m["shards"][index].__setitem__(key, value)


SHARDS = [
    (lambda m: rename(m["shards"][1], "sha256", "sha265"),
     "shards[1] (shard-00001.npz) has an unknown key 'sha265' (did you mean 'sha256'?)"),
    (lambda m: rename(m["shards"][0], "file", "flie"),
     "shards[0] has an unknown key 'flie' (did you mean 'file'?)"),
    (lambda m: rename(m["shards"][0], "windows", "window"),
     "shards[0] (shard-00000.npz) has an unknown key 'window' (did you mean 'windows'?)"),
    (lambda m: m["shards"].__setitem__(1, "shard-00001.npz"),
     "shards[1] must be an object, got 'shard-00001.npz'"),
    (_shard(1, "episodes", [2]), "shards[1] (shard-00001.npz) key 'episodes' must be [start,"),
    (_shard(1, "episodes", [2, 2]), "key 'episodes' must be [start, stop] with 0 <= start < stop"),
    (_shard(1, "episodes", [3, 2]), "key 'episodes' must be [start, stop] with 0 <= start < stop"),
    (_shard(1, "episodes", [2, 4]), "'episodes' must be [start, stop] with 0 <= start < stop <= 3"),
    (_shard(1, "episodes", ["2", 3]), "key 'episodes' must be [start, stop]"),
    (_shard(1, "episodes", {"start": 2}), "key 'episodes' must be [start, stop]"),
    (_shard(0, "windows", -1), "shards[0] (shard-00000.npz) key 'windows' must be an integer >= 0"),
    (_shard(0, "windows", "8"), "key 'windows' must be an integer >= 0, got '8'"),
    (_shard(0, "sha256", "abc"), "key 'sha256' must be a SHA-256 digest (64 lowercase hex digits)"),
    (_shard(0, "sha256", "A" * 64), "key 'sha256' must be a SHA-256 digest"),
    (_shard(0, "sha256", None), "key 'sha256' must be a SHA-256 digest"),
    (_shard(0, "solve_failures", -2), "key 'solve_failures' must be an integer >= 0, got -2"),
    (_shard(0, "file", "../shard-00000.npz"), "key 'file' must be a file name in the dataset"),
    (_shard(0, "file", ".shard-00000.tmp-x.npz"), "key 'file' must be a file name in the dataset"),
    (_shard(0, "file", 3), "shards[0] key 'file' must be a file name in the dataset folder, got 3"),
    (_shard(1, "file", "shard-00000.npz"),
     "shards[1] (shard-00000.npz) key 'file' repeats the file of shards[0]"),
]  # fmt: skip


@pytest.mark.parametrize("damage, expected", SHARDS, ids=[e for _, e in SHARDS])
def test_a_bad_shard_entry_is_named_with_its_index_and_file(plain, tmp_path, damage, expected):
    m = _manifest(plain)
    damage(m)
    message = problem(tmp_path, m)
    assert expected in message, message


@pytest.mark.parametrize("key", SHARD_REQUIRED)
def test_a_missing_shard_key_is_named(plain, tmp_path, key):
    m = _manifest(plain)
    del m["shards"][1][key]
    place = "shards[1]" if key == "file" else "shards[1] (shard-00001.npz)"
    assert f"{place} lacks the key {key!r}" in problem(tmp_path, m)


def test_a_misspelt_shard_key_is_a_dataset_error_when_opening(plain, tmp_path):
    """Before, a typo in a shard's `sha256` or `file` was a `KeyError` from deep inside."""
    folder = Path(shutil.copytree(plain, tmp_path / "copy"))
    m = _manifest(folder)
    rename(m["shards"][0], "sha256", "sha_256")
    (folder / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(DatasetError, match=re.escape("unknown key 'sha_256' (did you mean")):
        load_dataset(folder)


# ---- frames and features -------------------------------------------------------------------------
def _frames(key: str, value):
    return lambda m: m["frames"].__setitem__(key, value)


def _frame_file(key: str, value):
    return lambda m: m["frames"]["files"]["shard-00000.npz"].__setitem__(key, value)


def _nuisance(key: str, value):
    return lambda m: m["frames"]["nuisance"].__setitem__(key, value)


def _feature(key: str, value):
    return lambda m: m["features"]["mean"].__setitem__(key, value)


FRAMES = "the manifest's 'frames' entry"
FEATURES = "the manifest's 'features' entry 'mean'"
FILE = "key 'files' entry 'shard-00000.npz'"
SIDE = [
    (lambda m: rename(m["frames"], "files", "fils"),
     f"{FRAMES} has an unknown key 'fils' (did you mean 'files'?)"),
    (lambda m: m["frames"].pop("size"), f"{FRAMES} lacks the key 'size'"),
    (_frames("size", 8), f"{FRAMES} key 'size' must be an integer in 16..1024, got 8"),
    (_frames("cue", None), f"{FRAMES} key 'cue' must be a string, got None"),
    (_frames("files", []), f"{FRAMES} key 'files' must be an object, got []"),
    (_frames("nuisance", 0.1), f"{FRAMES} key 'nuisance' must be an object, got 0.1"),
    (lambda m: rename(m["frames"]["nuisance"], "tint", "tnt"),
     f"{FRAMES} key 'nuisance' has an unknown key 'tnt' (did you mean 'tint'?)"),
    (_nuisance("brightness", [1.2, 0.8]), "key 'brightness' must be [low, high] with 0 < low"),
    (_nuisance("texture", "yes"), "key 'nuisance' key 'texture' must be true or false"),
    (_nuisance("pixel_noise", -3.0), "key 'pixel_noise' must be a finite number >= 0"),
    (lambda m: m["frames"]["files"]["shard-00000.npz"].pop("sha256"),
     f"{FRAMES} {FILE} lacks the key 'sha256'"),
    (lambda m: rename(m["frames"]["files"]["shard-00000.npz"], "file", "flie"),
     f"{FRAMES} {FILE} has an unknown key 'flie' (did you mean 'file'?)"),
    (_frame_file("sha256", "0" * 63), f"{FRAMES} {FILE} key 'sha256' must be a SHA-256 digest"),
    (_frame_file("file", "/tmp/x.npz"), f"{FRAMES} {FILE} key 'file' must be a file name"),
    (lambda m: m["frames"]["files"].__setitem__("../x", {"file": "x", "sha256": SHA}),
     f"{FRAMES} key 'files' entry '../x': the key must be a shard's file name"),
    (lambda m: rename(m["features"]["mean"], "dim", "dims"),
     f"{FEATURES} has an unknown key 'dims' (did you mean 'dim'?)"),
    (_feature("dim", 0), f"{FEATURES} key 'dim' must be an integer >= 1, got 0"),
    (_feature("frames", {"size": 16}), f"{FEATURES} key 'frames' lacks the key 'renderer'"),
    (lambda m: rename(m["features"]["mean"]["frames"], "cue", "clue"),
     f"{FEATURES} key 'frames' has an unknown key 'clue' (did you mean 'cue'?)"),
    (lambda m: m["features"]["mean"]["files"]["shard-00000.npz"].pop("file"),
     f"{FEATURES} {FILE} lacks the key 'file'"),
    (lambda m: m["features"].__setitem__("bad key/", m["features"]["mean"]),
     "'features' entry 'bad key/': a backbone key must be letters, digits and @+._- only"),
    (lambda m: m["features"].__setitem__("mean", []), f"{FEATURES} must be an object, got []"),
]  # fmt: skip


@pytest.mark.parametrize("damage, expected", SIDE, ids=[e for _, e in SIDE])
def test_a_bad_frames_or_features_entry_is_named(side, tmp_path, damage, expected):
    m = _manifest(side)
    damage(m)
    message = problem(tmp_path, m)
    assert expected in message, message


def test_features_without_frame_settings_are_accepted(side, tmp_path):
    """Features may record `{}` for the frames they came from (made without frames)."""
    m = _manifest(side)
    m["features"]["mean"]["frames"] = {}
    folder = tmp_path / "ok"
    folder.mkdir()
    (folder / "manifest.json").write_text(json.dumps(m))
    assert read_manifest(folder) == m
