"""Multi-modal fusion: adding camera frames to a trained trajectory belief.

`train_multimodal` (`inverse-games train --modalities image,trajectory`) turns a run
trained by episodes into a `belief.MultiModalVAE`: it fits the frame path
(`fit_multimodal`: the frame expert of a product of experts, or a joint encoder) and the
image decoder `p(f | c, z)` (`fit_feature_decoder`) on the frames' features, with the
settings of `FusionConfig`.
"""

from ._fit_feature_decoder import fit_feature_decoder
from ._fit_multimodal import fit_multimodal
from ._train_multimodal import FusionConfig, latent_targets, train_multimodal

__all__ = [
    "FusionConfig",
    "fit_feature_decoder",
    "fit_multimodal",
    "latent_targets",
    "train_multimodal",
]
