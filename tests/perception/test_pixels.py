"""Raw pixels as features (`RawPixels`) and the CNN that reads them (`PixelCNN`), against
squares cut by hand and a convolution written out in numpy."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from inverse_games.inference.belief._pixel_cnn import PixelCNN
from inverse_games.perception import RawPixels, backbone, image_side

FRAME = np.random.default_rng(0).integers(0, 256, (20, 20, 3), dtype=np.uint8)


def test_the_opponent_s_square_is_passed_on_as_it_is():
    net = backbone("pixels@8+crop8")
    assert net.name == "pixels@8+crop8" and net.dim == 192
    got = np.asarray(net(FRAME, jnp.array([10.3, 6.6])))  # column 10, row 7
    want = FRAME[3:11, 6:14].astype(np.float32) / np.float32(255.0)
    np.testing.assert_allclose(got, want.reshape(-1), rtol=1e-6)  # XLA's x / 255, to an ulp
    assert image_side(got.size) == 8


def test_a_frame_of_another_size_is_resized():
    half = np.zeros((20, 20, 3), np.uint8)
    half[:, :10, 0] = 255  # left red, right black
    out = np.asarray(RawPixels(size=10)(half)).reshape(10, 10, 3)
    assert np.all(out[:, :4, 0] > 0.99) and np.all(out[:, 6:, 0] < 0.01)
    np.testing.assert_array_equal(out[..., 1:], 0.0)
    flat = np.full((20, 20, 3), 0.25, np.float32)  # floats in [0, 1] are taken as they are
    np.testing.assert_allclose(np.asarray(RawPixels(size=5)(flat)), 0.25, rtol=1e-6)


def test_bad_frames_sizes_and_names_are_refused():
    with pytest.raises(ValueError, match=r"a frame has shape \(H, W, 3\), got \(20, 20\)"):
        RawPixels(size=8)(FRAME[..., 0])
    with pytest.raises(ValueError, match="size must be an integer in 4..128"):
        RawPixels(size=2)
    with pytest.raises(ValueError, match="pixels@SIZE"):
        backbone("pixels@big")
    with pytest.raises(ValueError, match="not a square RGB image"):
        image_side(1280)
    with pytest.raises(ValueError, match=r"flattened 8 x 8 RGB image \(192,\), got shape \(191,\)"):
        PixelCNN(8, key=jax.random.PRNGKey(0))(jnp.zeros(191))


@pytest.mark.parametrize("side", [24, 9, 8])
def test_the_cnn_reads_the_flattened_image_in_its_layout(side):
    cnn = PixelCNN(side, key=jax.random.PRNGKey(0))
    image = np.random.default_rng(side).standard_normal((side, side, 3))
    out = cnn(jnp.asarray(image.reshape(-1)))
    assert out.shape == (cnn.out_dim,)
    # The first convolution at output cell (r, c) (stride 2), written out: the 3 x 3
    # neighbourhood of pixel (2r, 2c) (zero outside the image) against the kernel of
    # output channel 0, plus its bias.
    conv = cnn.convs[0]
    kernel, bias = np.asarray(conv.weight)[0], float(np.asarray(conv.bias)[0, 0, 0])  # (3, 3, 3)
    padded = np.pad(image, ((1, 1), (1, 1), (0, 0)))
    first = np.asarray(conv(jnp.asarray(image.transpose(2, 0, 1), jnp.float32)))  # (16, s, s)
    last = (side - 1) // 2
    for r, c in [(0, 0), (1, 2), (last, last - 1)]:
        patch = padded[2 * r : 2 * r + 3, 2 * c : 2 * c + 3].transpose(2, 0, 1)  # (3, 3, 3)
        want = np.sum(patch * kernel) + bias
        np.testing.assert_allclose(first[0, r, c], want, rtol=1e-4, atol=1e-5)
