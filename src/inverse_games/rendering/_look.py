"""What a frame shows besides the scene's geometry: each vehicle's look, and the nuisance
variation of one frame (lighting, colour cast, camera pose, background, sensor noise).

Nuisance carries no intent. Without it a visual backbone can learn a lookup of exact
pixel values instead of the cue (a car's colour, its shape), and an image model trained on
one rendering setup fails on the next; with it, the only stable signal is the cue.
"""

from __future__ import annotations

import math
from typing import Literal

import equinox as eqx
import numpy as np

Colour = tuple[int, int, int]

KINDS = ("car", "truck")


def _check_colour(name: str, colour) -> None:
    if (
        not isinstance(colour, tuple)
        or len(colour) != 3
        or not all(isinstance(c, int) and 0 <= c <= 255 for c in colour)
    ):
        raise ValueError(f"{name} must be an (r, g, b) tuple of integers in 0..255, got {colour!r}")


class VehicleLook(eqx.Module):
    """How one vehicle is drawn: `kind` (`"car"` or `"truck"`, which sets its size,
    `VEHICLE_SIZES`) and its body `colour` (r, g, b in 0..255)."""

    kind: Literal["car", "truck"] = eqx.field(default="car", static=True)
    colour: Colour = eqx.field(default=(200, 200, 200), static=True)

    def __check_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"VehicleLook: kind must be one of {KINDS}, got {self.kind!r}")
        _check_colour("VehicleLook: colour", self.colour)


class Nuisance(eqx.Module):
    """The nuisance of one frame (the defaults leave the frame as drawn).

    - `brightness`: gain on every pixel (1 = as drawn);
    - `tint`: per-channel offset, in units of the full range (0.05 = 13 levels of 255);
    - `camera_shift`: `(dx, dy)` of the camera in the scenario's length units;
    - `camera_rotation`: of the camera about the frame's centre, radians;
    - `texture_seed`: the background texture (grass and gravel noise); `None` = plain;
    - `pixel_noise`: standard deviation of Gaussian sensor noise, in levels of 255, drawn
      from `noise_seed`.
    """

    brightness: float = eqx.field(default=1.0, static=True)
    tint: tuple[float, float, float] = eqx.field(default=(0.0, 0.0, 0.0), static=True)
    camera_shift: tuple[float, float] = eqx.field(default=(0.0, 0.0), static=True)
    camera_rotation: float = eqx.field(default=0.0, static=True)
    texture_seed: int | None = eqx.field(default=None, static=True)
    pixel_noise: float = eqx.field(default=0.0, static=True)
    noise_seed: int = eqx.field(default=0, static=True)

    def __check_init__(self):
        if not (math.isfinite(self.brightness) and self.brightness > 0):
            raise ValueError(f"Nuisance: brightness must be > 0, got {self.brightness}")
        for name, value, n in (
            ("tint", self.tint, 3),
            ("camera_shift", self.camera_shift, 2),
        ):
            if len(value) != n or not all(math.isfinite(v) for v in value):
                raise ValueError(f"Nuisance: {name} must be {n} finite numbers, got {value!r}")
        if not math.isfinite(self.camera_rotation):
            raise ValueError(
                f"Nuisance: camera_rotation must be finite, got {self.camera_rotation}"
            )
        if not (math.isfinite(self.pixel_noise) and self.pixel_noise >= 0):
            raise ValueError(f"Nuisance: pixel_noise must be >= 0, got {self.pixel_noise}")


class NuisanceRange(eqx.Module):
    """The distribution frames' nuisance is drawn from (`sample`): brightness uniform in
    `brightness`, tint uniform in `+-tint` per channel, camera shift uniform in
    `+-camera_shift` (length units) per axis, rotation uniform in `+-camera_rotation`
    (radians), a fresh background texture per frame (if `texture`), and sensor noise of
    `pixel_noise` levels. The defaults are mild: a car stays recognisable, its colour
    stays its colour, and no two frames are pixel-identical."""

    brightness: tuple[float, float] = eqx.field(default=(0.75, 1.25), static=True)
    tint: float = eqx.field(default=0.05, static=True)
    camera_shift: float = eqx.field(default=0.04, static=True)
    camera_rotation: float = eqx.field(default=0.05, static=True)
    texture: bool = eqx.field(default=True, static=True)
    pixel_noise: float = eqx.field(default=3.0, static=True)

    def __check_init__(self):
        lo, hi = self.brightness
        if not (0 < lo <= hi):
            raise ValueError(
                f"NuisanceRange: brightness must be 0 < lo <= hi, got {self.brightness}"
            )
        for name in ("tint", "camera_shift", "camera_rotation", "pixel_noise"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"NuisanceRange: {name} must be >= 0, got {getattr(self, name)}")

    def sample(self, *, rng: np.random.Generator) -> Nuisance:
        """One frame's nuisance."""
        lo, hi = self.brightness
        return Nuisance(
            brightness=float(rng.uniform(lo, hi)),
            tint=tuple(float(v) for v in rng.uniform(-self.tint, self.tint, 3)),
            camera_shift=tuple(float(v) for v in rng.uniform(-1, 1, 2) * self.camera_shift),
            camera_rotation=float(rng.uniform(-1, 1) * self.camera_rotation),
            texture_seed=int(rng.integers(2**31)) if self.texture else None,
            pixel_noise=self.pixel_noise,
            noise_seed=int(rng.integers(2**31)),
        )


NO_NUISANCE = NuisanceRange(
    brightness=(1.0, 1.0), tint=0.0, camera_shift=0.0, camera_rotation=0.0, texture=False,
    pixel_noise=0.0,
)  # fmt: skip
