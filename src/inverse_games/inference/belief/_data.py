"""Training material from a dataset: windows with their known parameters, checked."""

from __future__ import annotations

import json

import numpy as np

from ..._io import sha256_bytes
from ...data import Dataset, DatasetError, scenario_config
from ...scenarios import AbstractScenario


class Windows:
    """Observation windows of one split, as numpy arrays (leading axis `N`).

    Attributes:
        observations: `(N, k)` raw windows (time-major, as the dataset stores them).
        initial_states: `(N, nx)` the state each window's game starts from.
        known: `(N, P)` the episode's flat game parameters (only their known part is
            used by a model; their hidden part is the truth).
        truth: `(N, d)` the hidden parameter (evaluation only).
        episode, start: `(N,)` where each window comes from.
        skipped: how many windows of the split were left out (failed simulation steps).
    """

    def __init__(
        self, observations, initial_states, known, truth, episode, start, skipped=0, states=None
    ):
        self.observations = np.asarray(observations)
        self.initial_states = np.asarray(initial_states)
        self.states = self.initial_states[:, None] if states is None else np.asarray(states)
        if self.states.shape[:1] != self.initial_states.shape[:1] or not np.array_equal(
            self.states[:, 0], self.initial_states
        ):
            raise ValueError(
                f"Windows: states {self.states.shape} must start with the initial states "
                f"{self.initial_states.shape}"
            )
        self.known = np.asarray(known)
        self.truth = np.asarray(truth)
        self.episode = np.asarray(episode)
        self.start = np.asarray(start)
        self.skipped = int(skipped)

    def __len__(self) -> int:
        return len(self.observations)

    def take(self, idx: np.ndarray) -> Windows:
        return Windows(
            self.observations[idx],
            self.initial_states[idx],
            self.known[idx],
            self.truth[idx],
            self.episode[idx],
            self.start[idx],
            states=self.states[idx],
        )

    def anchors(self, segment: int | None, window: int) -> np.ndarray:
        """`(N, S, nx)` the true states the `S = ceil(window / segment)` segments of each
        window start from: rows `0, segment, 2 segment, ...` of `states` (`None`: the
        initial state alone, `S = 1`)."""
        if segment is None or segment >= window:
            return self.initial_states[:, None]
        if self.states.shape[1] < window:
            raise ValueError(
                f"Windows: segments of {segment} steps need the states of all {window} "
                f"steps of a window, these windows hold {self.states.shape[1]}"
            )
        return self.states[:, :window:segment]


def check_dataset(dataset: Dataset, scenario: AbstractScenario | None = None) -> AbstractScenario:
    """The dataset's scenario, after checking that it is usable for inference (windows as
    long as the game's horizon) and, if `scenario` is given, that it is the same scenario
    with the same numbers."""
    ds_scenario = dataset.scenario
    if scenario is not None:
        if scenario_config(ds_scenario) != scenario_config(scenario):
            raise DatasetError(
                f"{dataset.folder}: dataset of scenario {ds_scenario.name!r} "
                f"({scenario_config(ds_scenario)['config']}), but the model was trained "
                f"on {scenario.name!r} ({scenario_config(scenario)['config']})"
            )
    window = int(dataset.manifest["window"])
    if window != ds_scenario.horizon:
        raise DatasetError(
            f"{dataset.folder}: windows of {window} steps, but the game's horizon is "
            f"{ds_scenario.horizon}; the observation model predicts one horizon"
        )
    return ds_scenario


def load_windows(dataset: Dataset, split: str, *, skip_failed: bool = True) -> Windows:
    """Windows of a split with each episode's parameters attached; with `skip_failed`,
    windows containing a failed simulation step (`failures` of the dataset: the agent
    did not play the equilibrium there) are left out."""
    w = dataset.windows(split)
    ep = dataset.episodes(split)
    row = {int(e): i for i, e in enumerate(ep["episode"])}
    idx = np.asarray([row[int(e)] for e in w["window_episode"]], dtype=int)
    window = int(dataset.manifest["window"])
    steps = w["window_start"][:, None] + np.arange(window)[None, :]
    keep = np.ones(len(idx), bool)
    if skip_failed:
        keep = ~ep["failures"][idx[:, None], steps].any(axis=1)
    return Windows(
        w["observations"][keep],
        w["initial_states"][keep],
        ep["params"][idx][keep],
        w["window_truth"][keep],
        w["window_episode"][keep],
        w["window_start"][keep],
        skipped=int((~keep).sum()),
        states=ep["states"][idx[:, None], steps][keep],
    )


def dataset_fingerprint(dataset: Dataset) -> dict:
    """What identifies a dataset's content: scenario, sizes, seed and a hash of the
    shards' checksums (a run resumed or evaluated on other data is refused)."""
    m = dataset.manifest
    digest = sha256_bytes(json.dumps(sorted(s["sha256"] for s in m["shards"])).encode())
    return {
        "scenario": m["scenario"],
        "episodes": m["episodes"],
        "window": m["window"],
        "seed": m["seed"],
        "shards_sha256": digest,
    }
