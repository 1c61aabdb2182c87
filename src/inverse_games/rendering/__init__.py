"""Camera frames of simulated scenes, for multi-modal observations.

`IntersectionRenderer` draws top-down RGB frames of the intersection with pygame
(headless; `pip install 'inverse-games[render]'`). What a frame shows besides the
geometry is explicit: each vehicle's `VehicleLook` (kind and colour), the intent cue of
the paper's two variants (`sample_looks`: `"colour"`, a blue car turns left and a red one
goes straight; `"type"`, trucks never turn left), and the frame's `Nuisance` (lighting,
tint, camera pose, background, sensor noise) drawn from a `NuisanceRange`.

`Camera` is the one place where scenario units become pixels. Another renderer (CARLA, a
real camera) plugs in by subclassing `AbstractRenderer`.

    renderer = IntersectionRenderer()
    ego, opponent, cls = sample_looks("colour", intent=0, rng=np.random.default_rng(0))
    frame = renderer.render_state(state, (ego, opponent), NuisanceRange().sample(rng=rng))
"""

from ._cue import CUES, INTENT_WEIGHTS, PALETTE, Cue, check_cue, cue_classes, sample_looks
from ._look import NO_NUISANCE, Nuisance, NuisanceRange, VehicleLook
from ._pygame import IntersectionRenderer
from ._renderer import VEHICLE_SIZES, AbstractRenderer, Camera, footprint

__all__ = [
    "CUES",
    "INTENT_WEIGHTS",
    "NO_NUISANCE",
    "PALETTE",
    "VEHICLE_SIZES",
    "AbstractRenderer",
    "Camera",
    "Cue",
    "IntersectionRenderer",
    "Nuisance",
    "NuisanceRange",
    "VehicleLook",
    "check_cue",
    "cue_classes",
    "footprint",
    "sample_looks",
]
