"""The built-in backbones by name: the key a backbone's features are cached under is
the name `backbone(name)` builds it from (so a run or a dataset names its features, and
the planners' camera rebuilds the same network)."""

from __future__ import annotations

from ._backbone import AbstractBackbone
from ._crop import ObjectCrop
from ._efficientnet import efficientnet_lite0
from ._pixels import RawPixels


def backbone(name: str) -> AbstractBackbone:
    """A built-in backbone by its `name` (the key its features are cached under):
    `efficientnet-lite0`, or `efficientnet-lite0@SIZE` (frames resized to SIZE first), or
    `pixels@SIZE` (the raw pixels at SIZE, `RawPixels`, for a network trained end to end),
    each followed by `+cropN` for object-centric features of the `N`-pixel square
    around a vehicle (`ObjectCrop`; for example `efficientnet-lite0@96+crop24`)."""
    head, plus, crop = name.rpartition("+crop")
    if plus:
        if not crop.isdigit():
            raise ValueError(f"unknown backbone {name!r}: +crop takes a pixel size (+crop24)")
        return ObjectCrop(backbone(head), size=int(crop))
    if name == "efficientnet-lite0":
        return efficientnet_lite0()
    head, _, size = name.partition("@")
    if head == "efficientnet-lite0" and size.isdigit() and int(size) >= 16:
        return efficientnet_lite0(resize=int(size))
    if head == "pixels" and size.isdigit():
        return RawPixels(size=int(size))
    raise ValueError(
        f"unknown backbone {name!r}: efficientnet-lite0, efficientnet-lite0@SIZE or "
        "pixels@SIZE (a backbone of your own is an AbstractBackbone you build yourself)"
    )
