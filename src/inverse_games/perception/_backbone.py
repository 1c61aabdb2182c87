"""The backbone interface: one frame in, one feature vector out.

Any `eqx.Module` with a `name` (the key its features are cached under), a feature size
`dim` and `__call__(frame)` mapping one `(H, W, 3)` frame (uint8, or floats in [0, 1])
to `(dim,)` features works everywhere a backbone is taken (`add_features`, the
multi-modal model); callers `jax.vmap` it.

A backbone of your own from a local weights file (DINOv2/v3, CLIP, a ResNet) plugs in by
subclassing `AbstractBackbone`: read its tensors with `read_state_dict(path)` (PyTorch
files, no PyTorch needed, no pickle code run) or `np.load` (numpy files), hold them as
arrays, and write its forward pass in JAX. `EfficientNetLite0` is the worked example.
"""

from __future__ import annotations

import abc

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float


class AbstractBackbone(eqx.Module):
    """A frozen image feature extractor (see the module docstring)."""

    @property
    @abc.abstractmethod
    def name(self) -> str:
        """The key its features are cached under (letters, digits and @+._-)."""

    @property
    @abc.abstractmethod
    def dim(self) -> int:
        """The feature size."""

    @abc.abstractmethod
    def __call__(self, frame: Array) -> Float[Array, " dim"]:
        """Features `(dim,)` of one frame `(H, W, 3)`."""


def float_frame(frame, owner: str) -> Float[Array, "H W 3"]:
    """A frame `(H, W, 3)` as float32 in [0, 1]: uint8 divided by 255, floats as they are;
    another shape is refused naming `owner`."""
    x = jnp.asarray(frame)
    if x.ndim != 3 or x.shape[-1] != 3:
        raise ValueError(f"{owner}: a frame has shape (H, W, 3), got {x.shape}")
    return x.astype(jnp.float32) / 255.0 if x.dtype == jnp.uint8 else x.astype(jnp.float32)
