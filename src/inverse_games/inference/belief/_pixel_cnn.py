"""A small CNN on raw pixels, trained end to end as the frame's expert of the belief.

`FusionConfig(expert="cnn")` puts `PixelCNN` in front of the frame expert's classifier
(`CueExpert`): the features are then the frame's pixels (a `RawPixels` backbone such as
`pixels@24+crop24`, the square around the opponent), z-normalised per pixel like any
features, and the network learns what in them tells the intent from the image path's
own loss (`fit_multimodal`), instead of reading a frozen ImageNet description.

Why this shape: at the crop's 24 pixels a car is about 7 x 4 pixels and a truck 13 x 5;
after three 3 x 3 convolutions of stride 2 each cell of the last map sees 15 pixels, a
whole vehicle, and that map (3 x 3) is flattened rather than averaged, so where in the
square a pattern lies (the vehicle's heading, its front and back) is kept. About 14,000
parameters in the convolutions, which run in float32 whatever the model's precision
(float64 convolutions on a CPU cost three times as much, and pixels carry 8 bits):
0.3 M multiply-adds a frame.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, PRNGKeyArray


class PixelCNN(eqx.Module):
    """`(side * side * 3,)` normalised pixels (row by row, channel last, as `RawPixels`
    flattens them) to `(out_dim,)` features: ReLU convolutions of `channels`, 3 x 3 with
    stride 2 and padding 1, in float32, then the last map flattened (in the input's
    precision)."""

    convs: tuple[eqx.nn.Conv2d, ...]
    side: int = eqx.field(static=True)

    def __init__(self, side: int, channels: tuple[int, ...] = (16, 32, 32), *, key: PRNGKeyArray):
        if not (isinstance(side, int) and side >= 4):
            raise ValueError(f"PixelCNN: side must be an integer >= 4, got {side!r}")
        if not (channels and all(isinstance(c, int) and c >= 1 for c in channels)):
            raise ValueError(f"PixelCNN: channels must be positive integers, got {channels}")
        keys = jax.random.split(key, len(channels))
        sizes = (3, *channels)
        self.convs = tuple(
            eqx.nn.Conv2d(a, b, 3, stride=2, padding=1, dtype=jnp.float32, key=k)
            for a, b, k in zip(sizes[:-1], sizes[1:], keys, strict=True)
        )
        self.side = side

    @property
    def out_dim(self) -> int:
        size = self.side
        for _ in self.convs:
            size = (size - 1) // 2 + 1  # stride 2, padding 1, kernel 3
        return self.convs[-1].out_channels * size * size

    def __call__(self, x: Float[Array, " P"]) -> Float[Array, " D"]:
        if jnp.shape(x) != (self.side * self.side * 3,):
            raise ValueError(
                f"PixelCNN: reads a flattened {self.side} x {self.side} RGB image "
                f"({self.side * self.side * 3},), got shape {jnp.shape(x)}"
            )
        image = jnp.transpose(x.reshape(self.side, self.side, 3), (2, 0, 1))  # (3, S, S)
        image = image.astype(self.convs[0].weight.dtype)
        for conv in self.convs:
            image = jax.nn.relu(conv(image))
        return image.reshape(-1).astype(x.dtype)
