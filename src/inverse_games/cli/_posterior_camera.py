"""`inverse-games posterior` on a camera run (a `MultiModalVAE`): the camera frame at the
end of a window beside the belief from the frame alone, the window alone and both.

The frame is the dataset's own (the frame of the window's last observed state, the one
training paired with that window) when the dataset has frames drawn as the model's
were; otherwise it is rendered by the model's camera (`CameraPerception.from_model`,
looks drawn from the episode's true intent), so that any dataset of the scenario works.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np


@dataclass(frozen=True)
class CameraView:
    """One frame and its features: `frame` `(H, W, 3)` uint8, `features` `(F,)` (the
    model's backbone), `source` says where the frame came from (for the printout)."""

    frame: np.ndarray
    features: np.ndarray
    source: str


@dataclass(frozen=True)
class CameraFigure:
    """What `camera_figure` wrote: `path`, the frame's `step` and `source`, and
    `frame_only_mass`, the frame-only belief's probability of the true intent."""

    path: Path
    step: int
    source: str
    frame_only_mass: float


def _shard_of(manifest: dict, episode: int) -> dict:
    return next(s for s in manifest["shards"] if s["episodes"][0] <= episode < s["episodes"][1])


def _dataset_view(model, dataset, episode: int, step: int, state: np.ndarray) -> CameraView:
    """The dataset's frame of `step` and its features (cached ones if the dataset has
    the model's backbone's features, else computed)."""
    from ..data import compute_features, load_features, load_frames
    from ..perception import backbone
    from ..rendering import Camera, IntersectionRenderer

    manifest = dataset.manifest
    entry = _shard_of(manifest, episode)
    row = episode - entry["episodes"][0]
    frame = load_frames(dataset.folder, entry, manifest)["frames"][row, step]
    source = f"the dataset's frame of step {step}"
    if model.backbone in manifest.get("features", {}):
        features = load_features(dataset.folder, model.backbone, entry, manifest)[row, step]
        return CameraView(frame, np.asarray(features), source)
    network = backbone(model.backbone)
    centres = None
    if getattr(network, "focused", False):  # the square around the opponent
        camera = Camera(size=int(manifest["frames"]["size"]))
        centres = IntersectionRenderer(camera=camera).subject_pixels(state[None])
    features = compute_features(network, frame[None], centres=centres, batch=1)[0]
    return CameraView(frame, features, source)


def _rendered_view(run, truth: np.ndarray, episode: int, step: int, state) -> CameraView:
    """A frame of `state` drawn by the model's camera, with looks from the episode's
    true goal `truth` `(2,)` as a dataset's frames have them (seeded by the episode, so
    the same command draws the same frame)."""
    import jax.numpy as jnp

    from ..data import episode_keys
    from ..planning import CameraPerception

    scenario = run.scenario
    camera = CameraPerception.from_model(scenario, run.model)
    params = scenario.params(jnp.asarray(truth))[None]  # the camera's scenario: an intersection
    looks = camera.init(scenario, state[None], params, key=episode_keys(0, episode, episode + 1))
    frame = camera.frames(looks, state[None], step)[0]
    features = np.asarray(camera.features(looks, state[None], step))[0]
    return CameraView(frame, features, f"step {step} rendered by the model's camera")


def camera_view(run, dataset, episode: int, step: int, states, truth) -> CameraView:
    """The frame of state `step` of `episode` (`states` `(S + 1, nx)`, `truth` its true
    hidden parameter `(2,)`) and its features (module docstring)."""
    state = np.asarray(states)[step]
    info = {k: v for k, v in (dataset.manifest.get("frames") or {}).items() if k != "files"}
    wanted = run.model.frame_settings
    if info and (not wanted or info == wanted):
        return _dataset_view(run.model, dataset, episode, step, state)
    return _rendered_view(run, truth, episode, step, state)


def camera_figure(
    run,
    dataset,
    episode: int,
    start: int,
    window: np.ndarray,
    states: np.ndarray,
    truth: np.ndarray,
    path: Path,
    *,
    samples: int,
) -> CameraFigure:
    """Draw the camera figure of the window starting at `start` (`window` its raw
    observation `(k,)`): the frame of its last observed state `start + T`, the prior,
    and the belief from the frame only, the window only, and both. `states` `(S + 1,
    nx)`: the episode; `truth` `(2,)`: its true goal."""
    import jax
    import jax.numpy as jnp

    from ..viz import plot_multimodal_posterior

    scenario, model = run.scenario, run.model
    step = start + scenario.horizon
    states = np.asarray(states)
    view = camera_view(run, dataset, episode, step, states, truth)
    key = jax.random.PRNGKey(3)
    frame_only = model.sample_posterior(None, samples, key=key, features=view.features)
    panels = {
        "prior": model.sample_prior(samples, key=key),
        "frame only": frame_only,
        "window only": model.sample_posterior(window, samples, key=key),
        "window and frame": model.sample_posterior(
            window, samples, key=key, features=view.features
        ),
    }
    prior = scenario.hidden_prior
    intent = int(prior.component(jnp.asarray(truth)))
    mass = float(np.mean(np.asarray(jax.vmap(prior.component)(frame_only)) == intent))
    png = plot_multimodal_posterior(
        scenario, view.frame, states[step], panels, truth, path,
        title=f"episode {episode}, window start {start}: the belief at step {step} from "
        f"its frame ({view.source}), its window, or both",
    )  # fmt: skip
    return CameraFigure(png, step, view.source, mass)
