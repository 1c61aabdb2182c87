"""Cached visual features: computed once per frame, read back bit for bit, paired with
the windows like the frames, repaired when damaged, and mismatches named. A tiny
backbone (the mean colour of a frame's centre and of the whole frame) stands in for a
network, so nothing large compiles."""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np
import pytest

pytest.importorskip("pygame")

from _handmade import STEPS, make_dataset  # noqa: E402

import inverse_games.data._features as features_module  # noqa: E402
from inverse_games.data import (  # noqa: E402
    DatasetError,
    FrameConfig,
    add_features,
    add_frames,
    compute_features,
    load_dataset,
    load_features,
)
from inverse_games.perception import AbstractBackbone  # noqa: E402


class MeanColour(AbstractBackbone):
    scale: float = 1.0
    name_: str = eqx.field(default="mean-colour", static=True)

    @property
    def name(self) -> str:
        return self.name_

    @property
    def dim(self) -> int:
        return 6

    def __call__(self, frame):
        x = jnp.asarray(frame, jnp.float32) / 255.0
        h, w = x.shape[:2]
        centre = x[h // 4 : 3 * h // 4, w // 4 : 3 * w // 4].mean(axis=(0, 1))
        return self.scale * jnp.concatenate([centre, x.mean(axis=(0, 1))])


@pytest.fixture
def dataset(tmp_path):
    return add_frames(make_dataset(tmp_path / "d"), FrameConfig(size=32), progress=False)


def test_features_are_cached_read_back_exactly_and_paired_with_windows(dataset, monkeypatch):
    key = add_features(dataset, MeanColour(), batch=8, progress=False)
    ds = load_dataset(dataset)
    frames = ds.episode_frames()["frames"]
    cached = ds.episode_features(key)
    assert cached.shape == (3, STEPS + 1, 6) and cached.dtype == np.float32
    # Read back bit for bit: the same computation (the same batch width) gives the same
    # bits; another batch width changes the last bits only (XLA's vectorised sums).
    flat = frames.reshape(-1, 32, 32, 3)
    assert np.array_equal(cached.reshape(-1, 6), compute_features(MeanColour(), flat, batch=8))
    np.testing.assert_allclose(
        cached.reshape(-1, 6), compute_features(MeanColour(), flat, batch=5), rtol=1e-6
    )
    np.testing.assert_allclose(cached[..., 3:], frames.mean(axis=(2, 3)) / 255.0, atol=1e-6)
    window = ds.window_features(key, "val")
    expect = compute_features(MeanColour(), ds.window_frames("val"), batch=8)
    assert np.array_equal(window, expect)
    # Nothing is computed again; a damaged file is, to the same bytes.
    monkeypatch.setattr(features_module, "compute_features", lambda *a, **k: pytest.fail("ran"))
    add_features(dataset, MeanColour(), progress=False)
    monkeypatch.undo()
    path = dataset / "features-mean-colour-00000.npz"
    original = path.read_bytes()
    path.write_bytes(original[:-50])
    shard = ds.manifest["shards"][0]
    with pytest.raises(DatasetError, match="checksum mismatch.*add_features"):
        load_features(dataset, key, shard)
    add_features(dataset, MeanColour(), progress=False)
    assert path.read_bytes() == original


def test_feature_mismatches_are_named(dataset, tmp_path):
    add_features(dataset, MeanColour(), progress=False)
    shard = load_dataset(dataset).manifest["shards"][0]
    with pytest.raises(DatasetError, match=r"no 'dino' features \(cached: \['mean-colour'\]\)"):
        load_features(dataset, "dino", shard)

    class Wider(MeanColour):
        @property
        def dim(self) -> int:
            return 7

    with pytest.raises(DatasetError, match="dimension 6.*gives 7"):
        add_features(dataset, Wider(), progress=False)
    with pytest.raises(ValueError, match="needs a `name`"):
        add_features(dataset, MeanColour(name_="bad name/"), progress=False)
    with pytest.raises(DatasetError, match="has no frames"):
        add_features(make_dataset(tmp_path / "plain"), MeanColour(), progress=False)
    with pytest.raises(ValueError, match=r"frames must be \(N, H, W, 3\) uint8, got \(4, 32, 32\)"):
        compute_features(MeanColour(), np.zeros((4, 32, 32), np.uint8))
