"""The ego's camera inside a planning loop: frame, features, then the belief.

A belief planner with a `perception` (`BPinE(..., perception=CameraPerception(...))`)
asks it, at every step, for the features of what its camera sees now, and passes them to
its belief model next to the observation window (`MultiModalVAE.sample_posterior(y, n,
key=..., features=f)`). Before a full window exists it uses the frame alone instead of
the prior: the cue is visible from the first step.

What the camera sees of each episode (the vehicles' looks) is fixed when the episode
starts (`init`): the opponent's look follows its true intent through the scenario's cue
(`sample_looks`), as the world would have it; the belief never sees the intent, only
the frames. Frames get fresh nuisance every step. The rendering runs on the host, so the
features are computed between the planner's compiled steps; their cost counts in the
planning step time.
"""

from __future__ import annotations

import abc

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, PyTree

from ..rendering import Camera, IntersectionRenderer, NuisanceRange, VehicleLook, sample_looks
from ..scenarios import Intersection


class AbstractPerception(eqx.Module):
    """The ego's sensor of visual features (module docstring)."""

    @abc.abstractmethod
    def init(self, scenario, initial_states, true_params, *, key) -> PyTree:
        """Per-episode state of the world's appearance (arrays with a leading `E`)."""

    @abc.abstractmethod
    def features(self, looks: PyTree, states: Float[Array, "E nx"], t: int) -> Float[Array, "E F"]:
        """Features `(E, F)` of every episode's frame of its present joint state."""


@eqx.filter_jit
def _batched(backbone, *inputs):
    return jax.vmap(backbone)(*inputs)


class CameraPerception(AbstractPerception):
    """Top-down frames of `scenario` (`IntersectionRenderer`, `size` pixels, the
    scenario's cue) through a frozen `backbone` (`inverse_games.perception`), with
    nuisance drawn from `nuisance` per frame. Seeds: the looks from the episode's planner
    key, each frame's nuisance from that key and the step."""

    scenario: Intersection
    backbone: eqx.Module
    size: int = eqx.field(default=96, static=True)
    nuisance: NuisanceRange = NuisanceRange()

    @classmethod
    def from_model(cls, scenario: Intersection, model) -> CameraPerception:
        """The camera a `MultiModalVAE` was fitted for: its backbone (by name,
        `inverse_games.perception.backbone`) and its training frames' size and nuisance
        (`model.frame_settings`), so that the planner's frames are drawn as those were."""
        from ..perception import backbone

        network = getattr(model, "backbone", None)
        if network is None or not hasattr(model, "frame_settings"):
            raise ValueError(
                "CameraPerception.from_model: the model has no image path (a MultiModalVAE: "
                "`inverse-games train --modalities image,trajectory`)"
            )
        frames = model.frame_settings
        if frames.get("cue", scenario.cue) != scenario.cue:
            raise ValueError(
                f"CameraPerception.from_model: the model saw frames with the {frames['cue']!r} "
                f"cue, the scenario has {scenario.cue!r}"
            )
        nuisance = dict(frames.get("nuisance") or {})
        if "brightness" in nuisance:
            nuisance["brightness"] = tuple(nuisance["brightness"])
        return cls(
            scenario, backbone(network), size=int(frames.get("size", 96)),
            nuisance=NuisanceRange(**nuisance),
        )  # fmt: skip

    def init(self, scenario, initial_states, true_params, *, key):
        if getattr(scenario, "cue", self.scenario.cue) != self.scenario.cue:
            raise ValueError(
                f"CameraPerception: the simulated scenario's cue is {scenario.cue!r}, the "
                f"camera's {self.scenario.cue!r}"
            )
        truth = np.asarray(jax.vmap(scenario.truth)(true_params))
        intents = [int(scenario.hidden_prior.component(jnp.asarray(g))) for g in truth]
        seeds = np.asarray(jax.random.key_data(key)).reshape(len(truth), -1)[:, -1]
        ego, opponent, kind = [], [], []
        for intent, seed in zip(intents, seeds, strict=True):
            rng = np.random.default_rng([int(seed), 7])
            e, o, _ = sample_looks(self.scenario.cue, intent, rng=rng)
            ego.append(e.colour)
            opponent.append(o.colour)
            kind.append(int(o.kind == "truck"))
        return {
            "ego_colour": np.asarray(ego, np.uint8),
            "opponent_colour": np.asarray(opponent, np.uint8),
            "opponent_kind": np.asarray(kind, np.int64),
            "seeds": seeds.astype(np.int64),
        }

    @property
    def renderer(self) -> IntersectionRenderer:
        """The camera's renderer (the frames and the opponent's pixel position)."""
        return IntersectionRenderer(scenario=self.scenario, camera=Camera(size=self.size))

    def frames(self, looks, states, t: int) -> np.ndarray:
        """`(E, size, size, 3)` uint8 frames of the present states."""
        renderer = self.renderer
        states = np.asarray(states)
        out = np.empty((len(states), self.size, self.size, 3), np.uint8)
        for e, state in enumerate(states):
            rng = np.random.default_rng([int(looks["seeds"][e]), 8, int(t)])
            pair = (
                VehicleLook("car", tuple(int(c) for c in looks["ego_colour"][e])),
                VehicleLook(
                    "truck" if looks["opponent_kind"][e] else "car",
                    tuple(int(c) for c in looks["opponent_colour"][e]),
                ),
            )
            out[e] = renderer.render_state(state, pair, self.nuisance.sample(rng=rng))
        return out

    def features(self, looks, states, t: int):
        frames = jnp.asarray(self.frames(looks, states, t))
        if not getattr(self.backbone, "focused", False):
            return _batched(self.backbone, frames)
        # Object-centric features: the square around where the opponent is observed.
        centres = self.renderer.subject_pixels(np.asarray(states))
        return _batched(self.backbone, frames, jnp.asarray(centres))
