"""Camera frames of a dataset's episodes (`generate --frames`), stored beside the shards.

Every state of every episode gets a frame, so that each window pairs with the frame at
its end (state `start + window`) and an opponent seen for only a few steps, with no
window yet, has its frames too. A shard's frames go to `frames-CCCCC.npz`:

    frames          (n, S + 1, size, size, 3) uint8  top-down RGB, one per state
    episode         (n,)                             the episodes, as in the shard
    look_class      (n,)                             index into `cue_classes(cue)`
    opponent_kind   (n,)                             0 = car, 1 = truck
    opponent_colour (n, 3), ego_colour (n, 3)        uint8 body colours

and the manifest's `"frames"` entry records how they were made (`FrameConfig`, the cue,
the renderer) and each file's SHA-256. Frames are a pure function of the episode's
states, its index and the dataset seed (looks from `default_rng([seed, e, 2])`, then
one `NuisanceRange.sample` per state), so rendering again repairs a missing or damaged
file bit for bit, and frames can be added to a dataset generated without them.
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import equinox as eqx
import numpy as np

from .._io import atomic_path
from ..rendering import CUES, Camera, IntersectionRenderer, NuisanceRange, sample_looks
from ._format import DatasetError, load_shard, read_manifest, sha256, whole_files, write_manifest
from ._manifest import FRAME_SIZES, NUISANCE_FIELDS
from ._scenario import scenario_from_config

FRAME_ARRAYS = ("frames", "episode", "look_class", "opponent_kind", "opponent_colour", "ego_colour")
REPAIR_FRAMES = "run the same `inverse-games generate ... --frames` command again to repair it"


class FrameConfig(eqx.Module):
    """How a dataset's frames are rendered: `size` x `size` pixels (96 by default:
    27.6 KB a frame, 1.5 GB for 700 episodes of 77 states; a car is 7 x 4 pixels, a
    truck 13 x 5), and the nuisance distribution. The intent cue is the scenario's
    (`Intersection.cue`)."""

    size: int = eqx.field(default=96, static=True)
    nuisance: NuisanceRange = NuisanceRange()

    def __check_init__(self):
        low, high = FRAME_SIZES
        if not (isinstance(self.size, int) and low <= self.size <= high):
            raise ValueError(
                f"FrameConfig: size must be an integer in {low}..{high}, got {self.size!r}"
            )

    def to_dict(self) -> dict:
        nuisance = self.nuisance
        plain = {f: _plain(getattr(nuisance, f)) for f in NUISANCE_FIELDS}
        return {"size": self.size, "nuisance": plain}


def _plain(value):
    return list(value) if isinstance(value, tuple) else value


def frame_config_from_dict(entry: dict) -> FrameConfig:
    nuisance = dict(entry["nuisance"])
    nuisance["brightness"] = tuple(nuisance["brightness"])
    return FrameConfig(size=int(entry["size"]), nuisance=NuisanceRange(**nuisance))


def frames_name(shard_file: str) -> str:
    """`shard-00003.npz` -> `frames-00003.npz`."""
    return "frames-" + shard_file.removeprefix("shard-")


def cue_of(scenario) -> str:
    return str(getattr(scenario, "cue", "none"))


def require_renderer(scenario) -> None:
    """Refuse a scenario that has no renderer, before any work is done for its frames."""
    if scenario.name != "intersection":
        raise DatasetError(
            f"frames: no renderer for the {scenario.name!r} scenario yet (frames are drawn "
            "for the intersection only)"
        )


def render_shard_frames(scenario, config: FrameConfig, seed: int, arrays: dict) -> dict:
    """The frames of one shard's episodes (`arrays` as `load_shard` returns them)."""
    require_renderer(scenario)
    cue = cue_of(scenario)
    if cue not in CUES:
        raise DatasetError(f"frames: unknown intent cue {cue!r}")
    renderer = IntersectionRenderer(scenario=scenario, camera=Camera(size=config.size))
    nuisance = config.nuisance
    prior = scenario.hidden_prior
    states, truth, episodes = arrays["states"], arrays["truth"], arrays["episode"]
    n, steps = states.shape[:2]
    frames = np.empty((n, steps, config.size, config.size, 3), np.uint8)
    looks = {"look_class": [], "opponent_kind": [], "opponent_colour": [], "ego_colour": []}
    for i, e in enumerate(episodes):
        intent = int(prior.component(np.asarray(truth[i])))
        rng = np.random.default_rng([seed, int(e), 2])
        ego, opponent, cls = sample_looks(cue, intent, rng=rng)
        for t in range(steps):
            frames[i, t] = renderer.render_state(
                states[i, t], (ego, opponent), nuisance.sample(rng=rng)
            )
        looks["look_class"].append(cls)
        looks["opponent_kind"].append(int(opponent.kind == "truck"))
        looks["opponent_colour"].append(opponent.colour)
        looks["ego_colour"].append(ego.colour)
    out = {"frames": frames, "episode": np.asarray(episodes)}
    out.update(
        {k: np.asarray(v, np.uint8 if "colour" in k else np.int64) for k, v in looks.items()}
    )
    return out


def _write_frames(path: Path, arrays: dict) -> str:
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            np.savez(f, **arrays)
        digest = sha256(tmp)
    return digest


def load_frames(
    folder: str | Path, shard: dict, manifest: dict | None = None
) -> dict[str, np.ndarray]:
    """The frames of one shard (its manifest entry), checked: file present, checksum,
    arrays and shapes `(n, S + 1, size, size, 3)` uint8 as the manifest says."""
    folder = Path(folder)
    manifest = read_manifest(folder) if manifest is None else manifest
    info = manifest.get("frames")
    if not info:
        raise DatasetError(f"{folder}: the dataset has no frames; generate it with --frames")
    entry = info["files"].get(shard["file"])
    if entry is None:
        raise DatasetError(f"{folder}: no frames for {shard['file']}; {REPAIR_FRAMES}")
    path = folder / entry["file"]
    if not path.is_file():
        raise DatasetError(f"{path}: frames file is missing; {REPAIR_FRAMES}")
    if sha256(path) != entry["sha256"]:
        raise DatasetError(f"{path}: checksum mismatch (truncated or modified); {REPAIR_FRAMES}")
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except (ValueError, OSError, EOFError, zipfile.BadZipFile) as err:
        raise DatasetError(f"{path}: unreadable frames file ({err})") from None
    missing = [k for k in FRAME_ARRAYS if k not in arrays]
    if missing:
        raise DatasetError(f"{path}: frames file lacks arrays {missing}")
    start, stop = shard["episodes"]
    size = int(info["size"])
    expect = (stop - start, int(manifest["steps"]) + 1, size, size, 3)
    if arrays["frames"].shape != expect or arrays["frames"].dtype != np.uint8:
        raise DatasetError(
            f"{path}: frames of shape {arrays['frames'].shape} ({arrays['frames'].dtype}), "
            f"expected {expect} uint8"
        )
    return arrays


def _frames_task(scenario, config_dict, seed, folder, shard):
    arrays = load_shard(Path(folder), shard)
    frames = render_shard_frames(scenario, frame_config_from_dict(config_dict), seed, arrays)
    digest = _write_frames(Path(folder) / frames_name(shard["file"]), frames)
    return {"file": frames_name(shard["file"]), "sha256": digest}


def add_frames(
    folder: str | Path,
    config: FrameConfig | None = None,
    *,
    workers: int = 1,
    progress: bool = True,
) -> Path:
    """Render the frames of a complete dataset (`FrameConfig`; default 96 x 96) into
    `frames-*.npz` files, shard by shard, each recorded in the manifest as soon as it is
    written: an interrupted call resumes, and a missing or damaged file (checksum) is
    rendered again. A dataset whose frames were made with another `config` is refused."""
    from .._parallel import run_tasks

    folder = Path(folder)
    config = FrameConfig() if config is None else config
    manifest = read_manifest(folder)
    if not manifest["complete"]:
        raise DatasetError(f"{folder}: incomplete dataset; finish its generation first")
    scenario = scenario_from_config(manifest["scenario"])
    require_renderer(scenario)
    settings = {"renderer": "intersection-pygame", "cue": cue_of(scenario), **config.to_dict()}
    info = manifest.get("frames") or {**settings, "files": {}}
    old = {k: v for k, v in info.items() if k != "files"}
    if old != settings:
        raise DatasetError(
            f"{folder}: has frames made with other settings ({old}); use another folder or "
            "remove its frames-*.npz files and the manifest's 'frames' entry"
        )
    info["files"] = whole_files(folder, info["files"])
    shards = sorted(manifest["shards"], key=lambda s: s["episodes"][0])
    todo = [s for s in shards if s["file"] not in info["files"]]
    manifest["frames"] = info
    write_manifest(folder, manifest)
    from tqdm.auto import tqdm

    bar = tqdm(total=len(shards), initial=len(shards) - len(todo), desc="frames", unit="shard",
               disable=not progress)  # fmt: skip

    def record(task, entry):
        info["files"][task[4]["file"]] = entry
        write_manifest(folder, manifest)
        bar.update(1)

    tasks = [(scenario, config.to_dict(), int(manifest["seed"]), str(folder), s) for s in todo]
    try:
        run_tasks(_frames_task, tasks, on_result=record, workers=min(workers, max(1, len(tasks))))
    finally:
        bar.close()
    return folder
