"""Reading datasets: validated, shard by shard (lazy), split by episode."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np

from ..scenarios import AbstractScenario
from ._features import load_features
from ._format import (
    EPISODE_ARRAYS,
    REPAIR,
    WINDOW_ARRAYS,
    DatasetError,
    load_shard,
    read_manifest,
)
from ._frames import load_frames
from ._scenario import scenario_from_config

SPLITS = ("train", "val", "all")


class Dataset:
    """A dataset folder written by `generate_dataset`.

    Opening reads and checks the manifest and that every shard file exists; shards are
    read (and checksummed) only when their data are needed. `windows(split)` gives the
    training material: observations, the windows' initial states and, for evaluation
    only, `window_truth` (the hidden parameter). Splits are by episode.
    """

    def __init__(self, folder: str | Path, *, verify: bool = True):
        self.folder = Path(folder)
        self.manifest = read_manifest(self.folder)
        self.verify = verify
        if not self.manifest["complete"]:  # a bool: `read_manifest` checks it
            raise DatasetError(
                f"{self.folder}: incomplete dataset (generation interrupted?); run the same "
                "generate command again to resume"
            )
        for entry in self.manifest["shards"]:
            if not (self.folder / entry["file"]).is_file():
                raise DatasetError(f"{self.folder / entry['file']}: shard is missing; {REPAIR}")
        covered = sorted(tuple(s["episodes"]) for s in self.manifest["shards"])
        expected, pos = [], 0
        for a, b in covered:
            if a != pos:
                expected.append((pos, a))
            pos = b
        if pos != self.manifest["episodes"] or expected:
            raise DatasetError(
                f"{self.folder}: shards do not cover all episodes (gaps {expected}); {REPAIR}"
            )
        self._val = np.asarray(self.manifest["val_episodes"], dtype=int)

    # ---- description ---------------------------------------------------------------------
    @property
    def scenario(self) -> AbstractScenario:
        return scenario_from_config(self.manifest["scenario"])

    @property
    def n_episodes(self) -> int:
        return int(self.manifest["episodes"])

    @property
    def n_windows(self) -> int:
        return int(sum(s["windows"] for s in self.manifest["shards"]))

    def summary(self) -> dict:
        m = self.manifest
        out = {
            "folder": str(self.folder),
            "scenario": m["scenario"]["name"],
            "episodes": self.n_episodes,
            "windows": self.n_windows,
            "val_episodes": len(m["val_episodes"]),
            "steps": m["steps"],
            "window": m["window"],
            "stride": m.get("stride", 1),
            "observation_noise": m.get("observation_noise", 0.0),
            "seed": m["seed"],
            "shards": len(m["shards"]),
            "solve_failures": int(sum(s.get("solve_failures", 0) for s in m["shards"])),
            "format_version": m["version"],
        }
        if m.get("frames"):  # size x size pixels, the intent cue
            out["frames"] = f"{m['frames']['size']}px, cue {m['frames']['cue']}"
        return out

    # ---- data ------------------------------------------------------------------------------
    def shards(self) -> Iterator[dict[str, np.ndarray]]:
        """Each shard's arrays in episode order (loaded one at a time)."""
        for entry in sorted(self.manifest["shards"], key=lambda s: s["episodes"][0]):
            yield load_shard(self.folder, entry, verify=self.verify)

    def _mask(self, episode_ids: np.ndarray, split: str) -> np.ndarray:
        if split not in SPLITS:
            raise ValueError(f"split must be one of {SPLITS}, got {split!r}")
        if split == "all":
            return np.ones(len(episode_ids), bool)
        in_val = np.isin(episode_ids, self._val)
        return in_val if split == "val" else ~in_val

    def windows(self, split: str = "train") -> dict[str, np.ndarray]:
        """Per-window arrays of a split, concatenated (plus any extra window arrays)."""
        parts: dict[str, list] = {}
        extra = tuple(self.manifest.get("extra_window_arrays", ()))
        for arrays in self.shards():
            keep = self._mask(arrays["window_episode"], split)
            for name in WINDOW_ARRAYS + extra:
                parts.setdefault(name, []).append(arrays[name][keep])
        return {k: np.concatenate(v) for k, v in parts.items()}

    def window_frames(self, split: str = "train") -> np.ndarray:
        """The frame at the end of every window of a split, `(W, size, size, 3)` uint8,
        in the order of `windows(split)`: window `k` (initial state `x_k`, observing
        `x_{k+1} .. x_{k+window}`) pairs with the frame of `x_{k+window}`, its last
        observed state. Needs frames (`generate --frames`)."""
        window = int(self.manifest["window"])
        parts = []
        for entry in sorted(self.manifest["shards"], key=lambda s: s["episodes"][0]):
            arrays = load_shard(self.folder, entry, verify=self.verify)
            frames = load_frames(self.folder, entry, self.manifest)["frames"]
            keep = self._mask(arrays["window_episode"], split)
            row = arrays["window_episode"][keep] - entry["episodes"][0]
            parts.append(frames[row, arrays["window_start"][keep] + window])
        return np.concatenate(parts)

    def episode_frames(self, split: str = "all") -> dict[str, np.ndarray]:
        """Per-episode frames and looks of a split (`frames (n, S + 1, size, size, 3)`,
        `look_class`, `opponent_kind`, colours; see `inverse_games.data._frames`)."""
        parts: dict[str, list] = {}
        for entry in sorted(self.manifest["shards"], key=lambda s: s["episodes"][0]):
            arrays = load_frames(self.folder, entry, self.manifest)
            keep = self._mask(arrays["episode"], split)
            for name, value in arrays.items():
                parts.setdefault(name, []).append(value[keep])
        return {k: np.concatenate(v) for k, v in parts.items()}

    def window_features(self, key: str, split: str = "train") -> np.ndarray:
        """Cached features (`add_features`, under backbone name `key`) of the frame at the
        end of every window of a split, `(W, dim)`, in the order of `windows(split)`."""
        window = int(self.manifest["window"])
        parts = []
        for entry in sorted(self.manifest["shards"], key=lambda s: s["episodes"][0]):
            arrays = load_shard(self.folder, entry, verify=self.verify)
            feats = load_features(self.folder, key, entry, self.manifest)
            keep = self._mask(arrays["window_episode"], split)
            row = arrays["window_episode"][keep] - entry["episodes"][0]
            parts.append(feats[row, arrays["window_start"][keep] + window])
        return np.concatenate(parts)

    def episode_features(self, key: str, split: str = "all") -> np.ndarray:
        """Cached features of every frame of a split's episodes, `(n, S + 1, dim)`."""
        parts = []
        for entry in sorted(self.manifest["shards"], key=lambda s: s["episodes"][0]):
            episodes = np.arange(*entry["episodes"])
            keep = self._mask(episodes, split)
            parts.append(load_features(self.folder, key, entry, self.manifest)[keep])
        return np.concatenate(parts)

    def episodes(self, split: str = "all") -> dict[str, np.ndarray]:
        """Per-episode arrays of a split (states, controls, params, failures, truth)."""
        parts: dict[str, list] = {}
        for arrays in self.shards():
            keep = self._mask(arrays["episode"], split)
            for name in EPISODE_ARRAYS:
                parts.setdefault(name, []).append(arrays[name][keep])
        return {k: np.concatenate(v) for k, v in parts.items()}


def load_dataset(folder: str | Path, *, verify: bool = True) -> Dataset:
    """Open a dataset folder (see `Dataset`)."""
    return Dataset(folder, verify=verify)
