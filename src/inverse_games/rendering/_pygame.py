"""Top-down frames of the intersection drawn with pygame (pygame-ce, the `render` extra).

Drawing happens on off-screen `pygame.Surface`s at `supersample` times the frame size and
is averaged down, which anti-aliases the edges of rotated vehicles (pygame's filled
polygons are not anti-aliased). Nuisance is applied in three places: the camera pose in
the projection (`Camera.to_pixels`), the background texture when drawing, and lighting,
tint and sensor noise on the finished pixels.
"""

from __future__ import annotations

import os
from collections.abc import Sequence

import equinox as eqx
import numpy as np
from jaxtyping import Float, UInt8

from ..scenarios import Intersection, road_polygon
from ._look import Nuisance, VehicleLook
from ._renderer import AbstractRenderer, Camera, footprint

GRASS = (70, 120, 60)
ASPHALT = (95, 95, 100)
MARKING = (235, 235, 235)
GLASS = (40, 55, 75)


def _pygame():
    # The support banner goes to stdout on import; pygame never needs a display here.
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    os.environ.setdefault("SDL_VIDEODRIVER", "offscreen")
    try:
        import pygame
    except ImportError:
        raise ImportError(
            "rendering frames needs pygame-ce: pip install 'inverse-games[render]'"
        ) from None
    return pygame


# A fixed bank of fine grain, cut at a random offset per frame: drawing fresh Gaussian
# noise for every pixel of every frame cost as much as the rest of the frame.
_GRAIN = np.random.default_rng(12345).normal(0, 1, (1024, 1024)).astype(np.float32)


def _texture(size: int, seed: int) -> np.ndarray:
    """A grass-and-gravel background `(size, size, 3)` uint8: smooth blotches (noise on a
    coarse grid, upsampled) plus fine grain, different for every seed."""
    rng = np.random.default_rng(seed)
    cells = -(-size // 16)
    coarse = rng.normal(0, 1, (cells, cells)).astype(np.float32)
    blotch = np.repeat(np.repeat(coarse, 16, axis=0), 16, axis=1)[:size, :size]
    i, j = rng.integers(0, _GRAIN.shape[0] - size, 2)
    light = 1 + 0.12 * blotch + 0.12 * _GRAIN[i : i + size, j : j + size]
    return np.clip(light[..., None] * np.asarray(GRASS, np.float32), 0, 255).astype(np.uint8)


class IntersectionRenderer(AbstractRenderer):
    """Top-down RGB frames of `scenario`'s crossing: grass, the road cross, dashed centre
    lines, and each vehicle as a rotated body with a windscreen at its front (a truck
    also shows its cab). `camera` places the view (default: 224 x 224 pixels over
    +-1.05 units, which holds both cars from their start)."""

    scenario: Intersection = Intersection()
    camera: Camera = Camera()
    supersample: int = eqx.field(default=2, static=True)

    def __check_init__(self):
        if not (isinstance(self.supersample, int) and 1 <= self.supersample <= 4):
            raise ValueError(
                f"IntersectionRenderer: supersample must be 1..4, got {self.supersample!r}"
            )

    def poses_of(self, state: Float[np.ndarray, " 8"]) -> Float[np.ndarray, "2 3"]:
        state = np.asarray(state, float)
        if state.shape != (8,):
            raise ValueError(f"poses_of: an intersection state has shape (8,), got {state.shape}")
        return state[np.array([[0, 1, 3], [4, 5, 7]])]

    def render(
        self,
        poses: Float[np.ndarray, "N 3"],
        looks: Sequence[VehicleLook],
        nuisance: Nuisance | None = None,
    ) -> UInt8[np.ndarray, "H W 3"]:
        pygame = _pygame()
        nuisance = Nuisance() if nuisance is None else nuisance
        poses = self.check_inputs(poses, looks)
        camera, s = self.camera, self.supersample
        n = camera.size * s
        surface = pygame.Surface((n, n))
        if nuisance.texture_seed is None:
            surface.fill(GRASS)
        else:  # at the frame's resolution; surfarray is (columns, rows)
            texture = _texture(camera.size, nuisance.texture_seed).transpose(1, 0, 2)
            pygame.surfarray.blit_array(surface, np.repeat(np.repeat(texture, s, 0), s, 1))
        a, b = camera.projection(nuisance, s)

        def px(points):
            return (np.asarray(points) @ a + b).tolist()

        pygame.draw.polygon(surface, ASPHALT, px(road_polygon(self.scenario)))
        _markings(pygame, surface, px, self.scenario, camera.pixels_per_unit * s)
        for pose, look in zip(poses, looks, strict=True):
            _vehicle(pygame, surface, px, pose, look)
        if s > 1:  # smoothscale averages the s x s blocks: anti-aliasing
            surface = pygame.transform.smoothscale(surface, (camera.size, camera.size))
        frame = pygame.surfarray.pixels3d(surface).transpose(1, 0, 2).astype(np.float32)
        frame = frame * nuisance.brightness + 255 * np.asarray(nuisance.tint, np.float32)
        if nuisance.pixel_noise > 0:
            rng = np.random.default_rng(nuisance.noise_seed)
            frame += nuisance.pixel_noise * rng.standard_normal(frame.shape, np.float32)
        return np.clip(np.rint(frame), 0, 255).astype(np.uint8)


def _markings(pygame, surface, px, scenario: Intersection, pixels_per_unit: float) -> None:
    """Dashed centre lines on the four arms (dashes of 0.06 with gaps of 0.06)."""
    ll, lw = scenario.lane_length, scenario.lane_width
    arms = [
        ((0, -ll / 2), (0, -lw / 2)),
        ((0, lw / 2), (0, ll / 2)),
        ((-ll / 3, 0), (-lw / 2, 0)),
        ((lw / 2, 0), (ll / 3, 0)),
    ]
    width = max(1, round(0.012 * pixels_per_unit))
    for a, b in arms:
        a, b = np.asarray(a, float), np.asarray(b, float)
        length = float(np.linalg.norm(b - a))
        for t in np.arange(0, length, 0.12):
            p, q = a + (b - a) * t / length, a + (b - a) * min(t + 0.06, length) / length
            pygame.draw.line(surface, MARKING, *px(np.stack([p, q])), width)


def _vehicle(pygame, surface, px, pose, look: VehicleLook) -> None:
    body = footprint(pose, look.kind)
    pygame.draw.polygon(surface, look.colour, px(body))
    front, back = body[:2], body[2:][::-1]  # front corners, then rear (same sides)
    # A windscreen across the body, 20-35% of the way back from the front; a truck's
    # cab (the front 30%) is drawn darker than its box so that its shape reads.
    if look.kind == "truck":
        cab = np.concatenate([front, (front + 0.3 * (back - front))[::-1]])
        dark = tuple(int(0.7 * c) for c in look.colour)
        pygame.draw.polygon(surface, dark, px(cab))
        a, b = 0.06, 0.16
    else:
        a, b = 0.2, 0.35
    screen = np.concatenate([front + a * (back - front), (front + b * (back - front))[::-1]])
    pygame.draw.polygon(surface, GLASS, px(screen))
