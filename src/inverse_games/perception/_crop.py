"""Object-centric features: a backbone run on the square of the frame around one vehicle.

A global average over a whole top-down frame dilutes what one vehicle looks like: at 96
pixels a car is 7 x 4 pixels and a truck 13 x 5, and EfficientNet-Lite0's pooled
features of the whole frame tell them apart no better than the base rate (77% on
held-out episodes, 78% cars). Perception stacks detect objects first and describe each
detection; `ObjectCrop` does the second half. It cuts a `size`-pixel square centred on
a pixel position (the vehicle's, from the position sensor through the nominal camera:
`AbstractRenderer.subject_pixels`) and runs its backbone on that square (resized by the
backbone's own `resize`). The same features then separate trucks from cars in 97% of the
held-out frames (docs/multimodal.md).

An `ObjectCrop` is called as `crop(frame, centre)`; `focused` tells the callers
(`inverse_games.data.add_features`, `inverse_games.planning.CameraPerception`) to pass
the centre.
"""

from __future__ import annotations

from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from ._backbone import AbstractBackbone


class ObjectCrop(AbstractBackbone):
    """`backbone`'s features of the `size x size` pixels centred on `centre`.

    `__call__(frame (H, W, 3), centre (2,))`: `centre` is the `(column, row)` pixel
    position (floats; rounded to the nearest pixel). A square reaching past the frame's
    edge repeats the edge pixels, so a vehicle entering the view still gets its square.
    Its cache key is the backbone's followed by `+crop<size>`."""

    backbone: AbstractBackbone
    size: int = eqx.field(default=24, static=True)
    focused: ClassVar[bool] = True

    def __check_init__(self):
        if not (isinstance(self.size, int) and self.size >= 8 and self.size % 2 == 0):
            raise ValueError(f"ObjectCrop: size must be an even integer >= 8, got {self.size!r}")

    @property
    def name(self) -> str:
        return f"{self.backbone.name}+crop{self.size}"

    @property
    def dim(self) -> int:
        return self.backbone.dim

    def __call__(
        self, frame: Array, centre: Float[Array, " 2"] | None = None
    ) -> Float[Array, " dim"]:
        frame = jnp.asarray(frame)
        if frame.ndim != 3 or frame.shape[-1] != 3:
            raise ValueError(f"ObjectCrop: a frame has shape (H, W, 3), got {frame.shape}")
        if centre is None:
            raise ValueError(
                "ObjectCrop: needs the vehicle's pixel position, crop(frame, centre) with "
                "centre = (column, row)"
            )
        centre = jnp.asarray(centre)
        if centre.shape != (2,):
            raise ValueError(f"ObjectCrop: centre is (column, row), got shape {centre.shape}")
        half = self.size // 2
        padded = jnp.pad(frame, ((half, half), (half, half), (0, 0)), mode="edge")
        # Top-left corner in the padded frame: the centre's pixel minus half, plus the pad.
        # dynamic_slice clamps a corner past the padded frame (a vehicle far outside the
        # view) to the nearest square, which is all edge pixels then.
        col, row = (jnp.rint(centre).astype(jnp.int32)[i] for i in (0, 1))
        zero = jnp.zeros((), jnp.int32)
        square = jax.lax.dynamic_slice(padded, (row, col, zero), (self.size, self.size, 3))
        return self.backbone(square)
