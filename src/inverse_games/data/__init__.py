"""Interaction datasets: sliding observation windows over simulated episodes."""

from ._dataset import Dataset, load_dataset
from ._features import add_features, compute_features, load_features
from ._format import FORMAT, VERSION, DatasetError
from ._frames import FrameConfig, add_frames, load_frames
from ._generate import generate_dataset
from ._scenario import same_scenario, scenario_config, scenario_from_config
from ._shards import episode_keys
from ._windows import extract_windows, window_starts

__all__ = [
    "FORMAT",
    "VERSION",
    "Dataset",
    "DatasetError",
    "FrameConfig",
    "add_features",
    "add_frames",
    "compute_features",
    "episode_keys",
    "extract_windows",
    "generate_dataset",
    "load_dataset",
    "load_features",
    "load_frames",
    "same_scenario",
    "scenario_config",
    "scenario_from_config",
    "window_starts",
]
