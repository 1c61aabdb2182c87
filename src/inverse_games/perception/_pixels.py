"""Raw pixels as features: the input of a network trained end to end inside the belief.

A frozen ImageNet backbone describes a frame with what mattered for ImageNet. The
alternative is to learn the description from the belief's own loss: `RawPixels` passes
the frame's pixels on unchanged (resized to `size`, scaled to [0, 1], flattened), so the
features cached with a dataset (`add_features`) are the image itself, and the image
path's network (`inference.FusionConfig(expert="cnn")`, a small CNN, `PixelCNN`) is
trained on them by the VAE's loss. Object-centric, as the frozen backbone's:
`pixels@24+crop24` is the 24-pixel square around the opponent (1728 features), which
keeps the cache small (7 kB a frame) and the network cheap.
"""

from __future__ import annotations

import equinox as eqx
import jax
from jaxtyping import Array, Float, UInt8

from ._backbone import AbstractBackbone, float_frame


class RawPixels(AbstractBackbone):
    """The frame resized to `size x size` (bilinear; unchanged at that size), scaled to
    [0, 1] and flattened row by row, channel last: `(size * size * 3,)`. Its cache key is
    `pixels@<size>`."""

    size: int = eqx.field(default=24, static=True)

    def __check_init__(self):
        if not (isinstance(self.size, int) and 4 <= self.size <= 128):
            raise ValueError(f"RawPixels: size must be an integer in 4..128, got {self.size!r}")

    @property
    def name(self) -> str:
        return f"pixels@{self.size}"

    @property
    def dim(self) -> int:
        return self.size * self.size * 3

    def __call__(
        self, frame: UInt8[Array, "H W 3"] | Float[Array, "H W 3"]
    ) -> Float[Array, " dim"]:
        x = float_frame(frame, "RawPixels")
        if x.shape[:2] != (self.size, self.size):
            x = jax.image.resize(x, (self.size, self.size, 3), "bilinear")
        return x.reshape(-1)


def image_side(dim: int) -> int:
    """The side `S` of square RGB images flattened to `dim = S * S * 3` features (a
    `RawPixels` backbone's), or a ValueError."""
    side = int(round((dim / 3) ** 0.5))
    if side < 4 or side * side * 3 != dim:
        raise ValueError(
            f"{dim} features are not a square RGB image (S * S * 3): a CNN image path needs "
            "raw pixels, a backbone such as pixels@24+crop24"
        )
    return side
