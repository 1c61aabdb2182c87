"""Built-in scenarios of the paper, each with all its parameters in one place."""

from ._base import AbstractScenario, flat_params
from ._groups import (
    GROUPS,
    box_entry_times,
    conflict_entry_times,
    intersection_groups,
    path_crossing_times,
    turns_left,
)
from ._highway import Highway
from ._intersection import CUE_WEIGHTS, Intersection, road_polygon
from ._prior import GoalMixture

SCENARIOS: dict[str, type[AbstractScenario]] = {"intersection": Intersection, "highway": Highway}


def register_scenario(cls: type[AbstractScenario]) -> type[AbstractScenario]:
    """Make a user-defined scenario known by its `name`, so that datasets and trained
    runs that name it can be opened (usable as a class decorator). Its numeric fields
    must be constructor arguments (they are stored in dataset manifests)."""
    if not (isinstance(cls, type) and issubclass(cls, AbstractScenario)):
        raise TypeError(f"register_scenario: {cls!r} is not an AbstractScenario subclass")
    name = getattr(cls, "name", None)
    if not isinstance(name, str) or not name:
        raise ValueError(f"register_scenario: {cls.__name__} needs a class attribute `name`")
    if SCENARIOS.get(name, cls) is not cls:
        raise ValueError(
            f"register_scenario: the name {name!r} is taken by {SCENARIOS[name].__name__}"
        )
    SCENARIOS[name] = cls
    return cls


__all__ = [
    "CUE_WEIGHTS",
    "GROUPS",
    "box_entry_times",
    "conflict_entry_times",
    "intersection_groups",
    "path_crossing_times",
    "turns_left",
    "SCENARIOS",
    "AbstractScenario",
    "GoalMixture",
    "Highway",
    "Intersection",
    "flat_params",
    "register_scenario",
    "road_polygon",
]
