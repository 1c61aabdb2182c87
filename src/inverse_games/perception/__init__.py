"""Visual features of camera frames for multi-modal observations.

`efficientnet_lite0()` is a frozen ImageNet backbone in JAX (EfficientNet-Lite0, weights
from the `vision` extra, read without PyTorch and verified against the PyTorch port);
`AbstractBackbone` is the interface a backbone of your own implements (DINO, CLIP from a
local weights file); `ObjectCrop` runs a backbone on the square around one vehicle
(object-centric features, `crop(frame, centre)`); `RawPixels` passes the pixels on,
for a network trained end to end inside the belief (`inference.FusionConfig(expert=
"cnn")`). `inverse_games.data.add_features` caches a backbone's features with a
dataset's frames.

    backbone = efficientnet_lite0()
    features = jax.vmap(backbone)(frames)  # (N, 96, 96, 3) uint8 -> (N, 1280)
"""

from ._backbone import AbstractBackbone
from ._crop import ObjectCrop
from ._efficientnet import EfficientNetLite0, efficientnet_lite0, weights_path
from ._pixels import RawPixels, image_side
from ._registry import backbone
from ._torch_file import WeightsError, read_state_dict

__all__ = [
    "AbstractBackbone",
    "EfficientNetLite0",
    "ObjectCrop",
    "RawPixels",
    "WeightsError",
    "backbone",
    "efficientnet_lite0",
    "image_side",
    "read_state_dict",
    "weights_path",
]
