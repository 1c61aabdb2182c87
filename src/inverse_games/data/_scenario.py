"""Scenarios as datasets, runs and studies store them: name and numbers, read back."""

from __future__ import annotations

import dataclasses

from ..scenarios import SCENARIOS, AbstractScenario
from ._format import DatasetError


def scenario_config(scenario: AbstractScenario) -> dict:
    """Name and numeric fields of a scenario (JSON-serialisable)."""
    fields = {
        f.name: getattr(scenario, f.name)
        for f in dataclasses.fields(scenario)
        if isinstance(getattr(scenario, f.name), int | float | str | bool)
    }
    return {"name": scenario.name, "config": fields}


def same_scenario(a, b) -> bool:
    """Whether two stored scenario entries (`scenario_config`) name the same scenario: both
    are read back through their class first, so an entry written before the scenario
    gained a field (which then takes its default) equals one that lists the default."""
    if a == b:
        return True
    try:
        return scenario_config(scenario_from_config(a)) == scenario_config(scenario_from_config(b))
    except (DatasetError, TypeError, ValueError, AttributeError):
        return False


def scenario_from_config(entry: dict) -> AbstractScenario:
    name = entry.get("name")
    if name not in SCENARIOS:
        raise DatasetError(f"unknown scenario {name!r} (known: {sorted(SCENARIOS)})")
    try:
        return SCENARIOS[name](**entry.get("config", {}))
    except TypeError as err:
        raise DatasetError(f"scenario {name!r}: bad configuration ({err})") from None
