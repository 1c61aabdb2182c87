"""The renderer interface and the one place where scenario units become pixels.

A renderer turns the vehicles' poses into an RGB frame. `IntersectionRenderer` draws a
top-down camera image with pygame (headless: it draws on off-screen surfaces and never
opens a window, so no video driver is involved). Another engine (CARLA, a game engine, a
real camera's calibrated projection) plugs in by subclassing `AbstractRenderer` and
implementing `render`; nothing downstream changes, since datasets and features only see
`(size, size, 3)` uint8 frames.
"""

from __future__ import annotations

import abc
import math
from collections.abc import Sequence

import equinox as eqx
import numpy as np
from jaxtyping import Float, UInt8

from ._look import Nuisance, VehicleLook

# Vehicle footprints, (length, width) in the scenario's length units. The intersection's
# lane is 0.3 wide and its collision radius 0.08, so a car of 0.16 x 0.09 fills its
# collision circle's diameter lengthwise (a 4.5 m car in a 3.5 m lane at 1 unit = 11.7
# m) and a truck of 0.28 x 0.11 is a 8 m rigid truck.
VEHICLE_SIZES: dict[str, tuple[float, float]] = {"car": (0.16, 0.09), "truck": (0.28, 0.11)}


class Camera(eqx.Module):
    """A top-down camera: the square `centre +- half_extent` (length units, y up) seen in
    `size x size` pixels (row 0 at the top). This is the only conversion from scenario
    units to pixels: `pixels_per_unit = size / (2 half_extent)`."""

    size: int = eqx.field(default=224, static=True)
    centre: tuple[float, float] = eqx.field(default=(0.0, 0.0), static=True)
    half_extent: float = eqx.field(default=1.05, static=True)

    def __check_init__(self):
        if not (isinstance(self.size, int) and self.size >= 16):
            raise ValueError(f"Camera: size must be an integer >= 16 pixels, got {self.size!r}")
        if not (math.isfinite(self.half_extent) and self.half_extent > 0):
            raise ValueError(f"Camera: half_extent must be > 0, got {self.half_extent}")

    @property
    def pixels_per_unit(self) -> float:
        return self.size / (2 * self.half_extent)

    def projection(
        self, nuisance: Nuisance | None = None, scale: int = 1
    ) -> tuple[Float[np.ndarray, "2 2"], Float[np.ndarray, " 2"]]:
        """`(A, b)` with pixel coordinates `(column, row) = p @ A + b` of points `p` in
        length units, for a frame of `scale * size` pixels seen with the nuisance's
        camera shift and rotation."""
        centre = np.asarray(self.centre, float)
        rot = np.eye(2)
        if nuisance is not None:  # the camera moves by the shift and turns by the angle
            centre = centre + np.asarray(nuisance.camera_shift)
            c, s = math.cos(-nuisance.camera_rotation), math.sin(-nuisance.camera_rotation)
            rot = np.array([[c, s], [-s, c]])
        k = self.pixels_per_unit * scale
        flip = np.array([[k, 0.0], [0.0, -k]])  # rows grow downwards
        a = rot @ flip
        return a, np.full(2, self.size * scale / 2) - centre @ a

    def to_pixels(
        self, points: Float[np.ndarray, "n 2"], nuisance: Nuisance | None = None, scale: int = 1
    ) -> Float[np.ndarray, "n 2"]:
        """Pixel coordinates `(column, row)` of points `(n, 2)` in length units
        (`projection`)."""
        a, b = self.projection(nuisance, scale)
        return np.asarray(points, float) @ a + b


def footprint(pose: Float[np.ndarray, " 3"], kind: str = "car") -> Float[np.ndarray, "4 2"]:
    """Corners `(4, 2)` of a vehicle of `kind` at `pose = (x, y, heading)` (length
    units, radians), front corners first."""
    length, width = VEHICLE_SIZES[kind]
    x, y, th = (float(v) for v in pose)
    c, s = math.cos(th), math.sin(th)
    local = np.array(
        [[length / 2, width / 2], [length / 2, -width / 2], [-length / 2, -width / 2],
         [-length / 2, width / 2]]
    )  # fmt: skip
    return local @ np.array([[c, s], [-s, c]]) + np.array([x, y])


class AbstractRenderer(eqx.Module):
    """Turns vehicle poses into an RGB frame.

    Subclasses implement `render(poses, looks, nuisance)`: `poses` `(N, 3)` are each
    vehicle's `(x, y, heading)` in the scenario's units (player order), `looks` one
    `VehicleLook` per vehicle, `nuisance` the frame's (`None`: none), and the result is
    a `(size, size, 3)` uint8 array.
    `render_state` takes a scenario's joint state instead (`poses_of`)."""

    camera: eqx.AbstractVar[Camera]

    @abc.abstractmethod
    def render(
        self,
        poses: Float[np.ndarray, "N 3"],
        looks: Sequence[VehicleLook],
        nuisance: Nuisance | None = None,
    ) -> UInt8[np.ndarray, "H W 3"]:
        """One frame."""

    @abc.abstractmethod
    def poses_of(self, state: Float[np.ndarray, " nx"]) -> Float[np.ndarray, "N 3"]:
        """Each vehicle's `(x, y, heading)` in a joint state of the scenario."""

    def render_state(
        self,
        state: Float[np.ndarray, " nx"],
        looks: Sequence[VehicleLook],
        nuisance: Nuisance | None = None,
    ) -> UInt8[np.ndarray, "H W 3"]:
        """One frame of a joint state (`poses_of`, then `render`)."""
        return self.render(self.poses_of(state), looks, nuisance)

    def subject_pixels(
        self, states: Float[np.ndarray, "n nx"], player: int = 1
    ) -> Float[np.ndarray, "n 2"]:
        """Pixel `(column, row)` of `player`'s position (default 1: the opponent) in
        each joint state `(n, nx)`, through the nominal camera (no nuisance): where a
        detector would put the vehicle, for object-centric features
        (`inverse_games.perception.ObjectCrop`)."""
        states = np.asarray(states, float)
        if states.ndim != 2:
            raise ValueError(f"subject_pixels: states must be (n, nx), got {states.shape}")
        if not np.all(np.isfinite(states)):
            raise ValueError("subject_pixels: states contain NaN or infinite values")
        positions = np.stack([self.poses_of(s)[player, :2] for s in states]).reshape(-1, 2)
        return self.camera.to_pixels(positions)

    def check_inputs(self, poses, looks) -> np.ndarray:
        poses = np.asarray(poses, float)
        if poses.ndim != 2 or poses.shape[1] != 3:
            raise ValueError(
                f"render: poses must have shape (N, 3) (x, y, heading), got {poses.shape}"
            )
        if not np.all(np.isfinite(poses)):
            raise ValueError("render: poses contain NaN or infinite values")
        if len(looks) != len(poses):
            raise ValueError(f"render: {len(poses)} poses but {len(looks)} looks")
        for look in looks:
            if not isinstance(look, VehicleLook):
                raise TypeError(f"render: looks must be VehicleLook, got {type(look).__name__}")
        return poses
