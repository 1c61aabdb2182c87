"""Visual intent cues: how the opponent's look depends on its intent, in the paper's two
multi-modal variants (and a baseline without a cue).

- `"none"`: every vehicle's colour is drawn from `PALETTE`; the frame says nothing of the
  intent.
- `"colour"`: a blue car turns left and a red car goes straight (a turn signal's
  stand-in); each is shaded by up to `SHADE` levels per channel so that the cue is a
  colour, not one pixel value.
- `"type"`: trucks never turn left. With intent weights (0.4, 0.6) (left, straight) and
  a truck for a third of the straight-on episodes, 80% of the opponents are cars
  (half of them turning) and 20% are trucks; colours from `PALETTE`.

The ego's colour is drawn from `PALETTE` in every variant (it carries no intent; blue and
red are not in the palette, so in `"colour"` only the opponent can wear them).
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from ..scenarios import CUE_WEIGHTS
from ._look import VehicleLook

Cue = Literal["none", "colour", "type"]
CUES: tuple[str, ...] = ("none", "colour", "type")

PALETTE: tuple[tuple[int, int, int], ...] = (
    (235, 235, 230),  # white
    (165, 168, 172),  # silver
    (45, 45, 50),  # black
    (40, 115, 65),  # dark green
    (225, 195, 45),  # yellow
)
BLUE = (40, 90, 220)
RED = (210, 40, 40)
SHADE = 20
TRUCK_GIVEN_STRAIGHT = 1 / 3

# Intent weights (left turn, straight) the scenario's goal prior takes under each cue.
INTENT_WEIGHTS = CUE_WEIGHTS


def check_cue(cue: str) -> None:
    if cue not in CUES:
        raise ValueError(f"unknown intent cue {cue!r} (known: {', '.join(CUES)})")


def _shaded(colour, rng: np.random.Generator) -> tuple[int, int, int]:
    shade = rng.integers(-SHADE, SHADE + 1, 3)
    return tuple(int(c) for c in np.clip(np.asarray(colour) + shade, 0, 255))


def cue_classes(cue: Cue) -> tuple[str, ...]:
    """Names of the look classes `sample_looks` returns under `cue`, by index."""
    check_cue(cue)
    return {"none": ("car",), "colour": ("blue car", "red car"), "type": ("car", "truck")}[cue]


def sample_looks(
    cue: Cue, intent: int, *, rng: np.random.Generator
) -> tuple[VehicleLook, VehicleLook, int]:
    """`(ego look, opponent look, look class)` for one episode whose opponent intent is
    `intent` (0 = left turn, 1 = straight, the scenario prior's component). The look
    class indexes `cue_classes(cue)` (for example 1 = truck under `"type"`)."""
    check_cue(cue)
    if intent not in (0, 1):
        raise ValueError(
            f"sample_looks: intent must be 0 (left turn) or 1 (straight), got {intent!r}"
        )
    ego = VehicleLook("car", PALETTE[int(rng.integers(len(PALETTE)))])
    palette = PALETTE[int(rng.integers(len(PALETTE)))]
    if cue == "colour":
        cls = 0 if intent == 0 else 1
        return ego, VehicleLook("car", _shaded(BLUE if cls == 0 else RED, rng)), cls
    if cue == "type":
        truck = intent == 1 and rng.uniform() < TRUCK_GIVEN_STRAIGHT
        return ego, VehicleLook("truck" if truck else "car", palette), int(truck)
    return ego, VehicleLook("car", palette), 0
