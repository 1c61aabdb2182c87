"""A dataset written by hand (straight-line states through `write_shard`), for the
frames and features tests: they check those and not the simulator, and compile nothing."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from inverse_games.data import extract_windows, scenario_config
from inverse_games.data._format import FORMAT, VERSION, shard_name, write_manifest, write_shard
from inverse_games.scenarios import Intersection

STEPS, WINDOW, SEED = 6, 3, 5


def _episode_states(scenario: Intersection, e: int) -> np.ndarray:
    """Both cars moving straight at 0.15 per second from their start (ego from a start
    that depends on the episode)."""
    x0 = np.asarray(scenario.initial_state(-1.0 + 0.05 * e))
    t = np.arange(STEPS + 1)[:, None] * scenario.dt
    states = np.repeat(x0[None], STEPS + 1, axis=0)
    states[:, 1] += 0.15 * t[:, 0]
    states[:, 5] -= 0.15 * t[:, 0]
    return states


def make_dataset(folder: Path, scenario=None, goals=((0.45, -0.15), (-0.15, -0.45), (0.45, -0.15))):
    """Three episodes in two shards (2 + 1), complete, without frames."""
    scenario = Intersection() if scenario is None else scenario
    folder.mkdir(parents=True)
    shards = []
    for index, (start, stop) in enumerate([(0, 2), (2, 3)]):
        states = np.stack([_episode_states(scenario, e) for e in range(start, stop)])
        truth = np.asarray(goals[start:stop], float)
        cut = [extract_windows(s, s[:, :4], WINDOW) for s in states]
        arrays = {
            "episode": np.arange(start, stop),
            "states": states,
            "controls": np.zeros((stop - start, STEPS, 4)),
            "params": np.zeros((stop - start, 4)),
            "failures": np.zeros((stop - start, STEPS), bool),
            "truth": truth,
            "window_episode": np.concatenate(
                [np.full(len(c[0]), e) for e, c in zip(range(start, stop), cut, strict=True)]
            ),
            "window_start": np.concatenate([c[0] for c in cut]),
            "initial_states": np.concatenate([c[1] for c in cut]),
            "observations": np.concatenate([c[2] for c in cut]),
            "window_truth": np.concatenate(
                [np.repeat(g[None], len(c[0]), 0) for g, c in zip(truth, cut, strict=True)]
            ),
        }
        digest = write_shard(folder / shard_name(index), arrays)
        shards.append(
            {
                "file": shard_name(index),
                "episodes": [start, stop],
                "windows": len(arrays["observations"]),
                "sha256": digest,
            }
        )
    write_manifest(
        folder,
        {
            "format": FORMAT, "version": VERSION, "scenario": scenario_config(scenario),
            "seed": SEED,
            "episodes": 3, "steps": STEPS, "window": WINDOW, "stride": 1, "chunk": 2,
            "observation_noise": 0.0, "val_episodes": [1], "shards": shards, "complete": True,
            "extra_window_arrays": [],
        },
    )  # fmt: skip
    return folder
