"""Frames of a dataset: one per state, paired with the windows' last states, made again
bit for bit from the states and the seed (so a missing or damaged file is repaired by
rendering again), and every damage or mismatch named.

The dataset is written by hand (`_handmade.make_dataset`), so that these tests check the
frames and not the simulator, and compile nothing.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pygame")

from _handmade import STEPS, WINDOW, make_dataset  # noqa: E402

import inverse_games.data._frames as frames_module  # noqa: E402
from inverse_games.data import (  # noqa: E402
    DatasetError,
    FrameConfig,
    add_frames,
    load_dataset,
    load_frames,
)
from inverse_games.data._format import (  # noqa: E402
    write_manifest,
)
from inverse_games.rendering import (  # noqa: E402
    NO_NUISANCE,
    Camera,
    IntersectionRenderer,
    VehicleLook,
)
from inverse_games.scenarios import Highway, Intersection  # noqa: E402

SMALL = FrameConfig(size=32, nuisance=NO_NUISANCE)


@pytest.fixture
def dataset(tmp_path) -> Path:
    return add_frames(make_dataset(tmp_path / "d"), SMALL, progress=False)


def test_frames_show_each_state_and_pair_with_the_window_ends(dataset):
    """Frame `t` of an episode is the renderer's picture of state `t` with the stored
    looks (no nuisance here, so exactly); each window gets the frame of its last
    observed state; the intent sets no look under the scenario's default cue."""
    ds = load_dataset(dataset)
    per_episode = ds.episode_frames("all")
    episodes = ds.episodes("all")
    assert per_episode["frames"].shape == (3, STEPS + 1, 32, 32, 3)
    renderer = IntersectionRenderer(camera=Camera(size=32))
    for i in range(3):
        looks = (
            VehicleLook("car", tuple(int(c) for c in per_episode["ego_colour"][i])),
            VehicleLook("car", tuple(int(c) for c in per_episode["opponent_colour"][i])),
        )
        for t in (0, STEPS):
            expect = renderer.render_state(episodes["states"][i, t], looks)
            assert np.array_equal(per_episode["frames"][i, t], expect)
    assert per_episode["look_class"].tolist() == [0, 0, 0]
    windows = ds.windows("train")
    paired = ds.window_frames("train")
    assert len(paired) == len(windows["observations"])
    for k in (0, len(paired) - 1):
        e, start = windows["window_episode"][k], windows["window_start"][k]
        row = np.nonzero(per_episode["episode"] == e)[0][0]
        assert np.array_equal(paired[k], per_episode["frames"][row, start + WINDOW])
    assert "32px, cue none" in ds.summary()["frames"]


def test_rerun_keeps_frames_and_repairs_missing_or_damaged_ones(dataset, monkeypatch):
    files = {p.name: p.read_bytes() for p in dataset.glob("frames-*.npz")}
    assert sorted(files) == ["frames-00000.npz", "frames-00001.npz"]
    # Nothing is rendered again when every file is whole.
    real = frames_module.render_shard_frames
    monkeypatch.setattr(frames_module, "render_shard_frames", lambda *a: pytest.fail("rendered"))
    add_frames(dataset, SMALL, progress=False)
    monkeypatch.setattr(frames_module, "render_shard_frames", real)
    (dataset / "frames-00000.npz").unlink()
    damaged = dataset / "frames-00001.npz"
    damaged.write_bytes(damaged.read_bytes()[:-100])
    shard = load_dataset(dataset).manifest["shards"][1]
    with pytest.raises(DatasetError, match="frames-00001.npz: checksum mismatch.*--frames"):
        load_frames(dataset, shard)
    with pytest.raises(DatasetError, match="frames-00000.npz: frames file is missing"):
        load_dataset(dataset).window_frames()
    add_frames(dataset, SMALL, progress=False)
    assert {p.name: p.read_bytes() for p in dataset.glob("frames-*.npz")} == files


def test_nuisance_and_looks_depend_on_seed_and_episode_only(tmp_path):
    """With nuisance, frames differ from step to step and episode to episode, but a
    second dataset of the same seed gets the same bytes."""
    config = FrameConfig(size=32)
    a = add_frames(make_dataset(tmp_path / "a"), config, progress=False)
    b = add_frames(make_dataset(tmp_path / "b"), config, progress=False)
    fa = load_dataset(a).episode_frames()["frames"]
    assert np.array_equal(fa, load_dataset(b).episode_frames()["frames"])
    assert not np.array_equal(fa[0, 0], fa[0, 1]) and not np.array_equal(fa[0, 0], fa[1, 0])


def test_bad_frames_and_settings_are_named(dataset, tmp_path):
    with pytest.raises(DatasetError, match="other settings"):
        add_frames(dataset, FrameConfig(size=48, nuisance=NO_NUISANCE), progress=False)
    plain = make_dataset(tmp_path / "plain")
    shard = load_dataset(plain).manifest["shards"][0]
    with pytest.raises(DatasetError, match="has no frames; generate it with --frames"):
        load_frames(plain, shard)
    # A frames file of the wrong size, with a matching checksum, is refused by shape.
    manifest = json.loads((dataset / "manifest.json").read_text())
    path = dataset / "frames-00000.npz"
    arrays = dict(np.load(path))
    arrays["frames"] = arrays["frames"][..., :2]
    manifest["frames"]["files"]["shard-00000.npz"]["sha256"] = frames_module._write_frames(
        path, arrays
    )
    write_manifest(dataset, manifest)
    with pytest.raises(
        DatasetError, match=r"frames of shape \(2, 7, 32, 32, 2\).*expected \(2, 7, 32, 32, 3\)"
    ):
        load_frames(dataset, manifest["shards"][0])
    with pytest.raises(DatasetError, match="no renderer for the 'highway'"):
        frames_module.render_shard_frames(Highway(), SMALL, 0, {})
    with pytest.raises(ValueError, match="size must be an integer in 16..1024"):
        FrameConfig(size=8)
    assert math.isfinite(SMALL.to_dict()["nuisance"]["tint"])


def test_the_scenario_cue_sets_the_looks(tmp_path):
    """Under the colour cue the stored look classes follow the episodes' intents (left,
    straight, left here) and the opponents are blue, red, blue; under the type cue no
    left-turning opponent is a truck."""
    colour = add_frames(
        make_dataset(tmp_path / "c", scenario=Intersection(cue="colour")), SMALL, progress=False
    )
    looks = load_dataset(colour).episode_frames()
    assert looks["look_class"].tolist() == [0, 1, 0]
    r, b = looks["opponent_colour"][:, 0].astype(int), looks["opponent_colour"][:, 2].astype(int)
    assert list(b > r) == [True, False, True]
    kind = add_frames(
        make_dataset(tmp_path / "t", scenario=Intersection(cue="type")), SMALL, progress=False
    )
    looks = load_dataset(kind).episode_frames()
    assert looks["opponent_kind"][[0, 2]].tolist() == [0, 0]
    assert load_dataset(kind).manifest["frames"]["cue"] == "type"
