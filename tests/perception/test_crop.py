"""Object-centric features (`ObjectCrop`) against squares cut by hand, and the depthwise
convolution of the JAX EfficientNet against XLA's grouped convolution."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from inverse_games.data._features import compute_features
from inverse_games.perception import AbstractBackbone, ObjectCrop, backbone
from inverse_games.perception._efficientnet import _Conv
from inverse_games.rendering import Camera, IntersectionRenderer


class Pixels(AbstractBackbone):
    """The square itself, flattened: the crop is what the backbone sees."""

    @property
    def name(self) -> str:
        return "pixels"

    @property
    def dim(self) -> int:
        return 8 * 8 * 3

    def __call__(self, frame):
        return jnp.asarray(frame, jnp.float32).reshape(-1)


FRAME = np.random.default_rng(0).integers(0, 256, (20, 20, 3), dtype=np.uint8)


def test_the_square_is_the_one_around_the_centre_with_edges_repeated():
    crop = ObjectCrop(Pixels(), size=8)
    inside = crop(FRAME, jnp.array([10.3, 6.6]))  # column 10, row 7
    np.testing.assert_array_equal(inside.reshape(8, 8, 3), FRAME[3:11, 6:14])
    # At the top-left corner: rows and columns before the frame repeat its first ones.
    corner = np.asarray(crop(FRAME, jnp.array([1.0, 0.0]))).reshape(8, 8, 3)
    padded = np.pad(FRAME, ((4, 4), (4, 4), (0, 0)), mode="edge")
    np.testing.assert_array_equal(corner, padded[0:8, 1:9])
    np.testing.assert_array_equal(corner[:4, :3], np.broadcast_to(FRAME[0, 0], (4, 3, 3)))
    # Batched with one centre per frame, as the datasets and the planners call it.
    batch = compute_features(crop, np.stack([FRAME, FRAME]), centres=np.array([[10.3, 6.6]] * 2))
    np.testing.assert_array_equal(batch[1], inside)


def test_a_crop_without_its_centre_or_with_a_wrong_one_is_refused():
    crop = ObjectCrop(Pixels(), size=8)
    with pytest.raises(ValueError, match="needs the vehicle's pixel position"):
        crop(FRAME)
    with pytest.raises(ValueError, match=r"centre is \(column, row\), got shape \(3,\)"):
        crop(FRAME, jnp.zeros(3))
    with pytest.raises(ValueError, match="needs each frame's pixel centres"):
        compute_features(crop, FRAME[None])
    with pytest.raises(ValueError, match=r"centres must be \(1, 2\) finite"):
        compute_features(crop, FRAME[None], centres=np.array([[np.nan, 1.0]]))
    with pytest.raises(ValueError, match="takes no centres"):
        compute_features(Pixels(), FRAME[None], centres=np.zeros((1, 2)))
    with pytest.raises(ValueError, match="even integer >= 8"):
        ObjectCrop(Pixels(), size=7)
    with pytest.raises(ValueError, match=r"\+crop takes a pixel size"):
        backbone("efficientnet-lite0+cropX")


def test_the_opponent_s_square_holds_the_opponent():
    """Through the nominal camera, the opponent's pixel position is where the renderer
    drew it: its square holds the vehicle's colour, the ego's square another one."""
    camera = Camera(size=96)
    renderer = IntersectionRenderer(camera=camera)
    state = np.array([0.0, -0.8, 0.1, np.pi / 2, -0.7, 0.0, 0.1, 0.0])
    from inverse_games.rendering import VehicleLook

    looks = (VehicleLook("car", (255, 255, 255)), VehicleLook("truck", (230, 20, 20)))
    frame = renderer.render_state(state, looks)
    col, row = np.rint(renderer.subject_pixels(state[None])[0]).astype(int)
    square = frame[row - 3 : row + 4, col - 3 : col + 4].reshape(-1, 3).astype(int)
    reddish = (square[:, 0] > 150) & (square[:, 1] < 90)
    assert reddish.mean() > 0.3
    ego_col, ego_row = np.rint(renderer.subject_pixels(state[None], player=0)[0]).astype(int)
    ego = frame[ego_row - 2 : ego_row + 3, ego_col - 2 : ego_col + 3].reshape(-1, 3).astype(int)
    assert not ((ego[:, 0] > 150) & (ego[:, 1] < 90)).any()


@pytest.mark.parametrize(("k", "stride", "size"), [(3, 1, 9), (3, 2, 10), (5, 2, 9), (5, 1, 6)])
def test_depthwise_convolution_equals_the_grouped_convolution(k, stride, size):
    rng = np.random.default_rng(k * 10 + stride)
    c = 4
    conv = _Conv(
        jnp.asarray(rng.standard_normal((k, k, 1, c)), jnp.float32),
        jnp.asarray(rng.standard_normal(c), jnp.float32),
        stride,
        c,
    )
    x = jnp.asarray(rng.standard_normal((size, size, c)), jnp.float32)
    ref = jax.lax.conv_general_dilated(
        x[None], conv.kernel, (stride, stride), "SAME",
        dimension_numbers=("NHWC", "HWIO", "NHWC"), feature_group_count=c,
    )[0] + conv.bias  # fmt: skip
    np.testing.assert_allclose(conv(x), ref, atol=2e-5, rtol=1e-5)
