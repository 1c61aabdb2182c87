"""The study's planners, built from their configurations (`PlannerConfig`).

A planner of `StudyConfig.planners` is a preset name (`PLANNER_PRESETS`: `"B-PinE"`,
`"B-PinE+paper"`, ...; a B-PinE name with several `+option`s joins them, see
`evaluation._planner_config`) or a `PlannerConfig`; its options left `None` take the
study's (`StudyConfig`'s B-PinE settings, `mle_steps`, `exact_grid`, `exact_noise`).
Names are plain text in `trials.csv` (no commas).
"""

from __future__ import annotations

from ..inference import ConfigError
from ..planning import (
    BMAP,
    BeliefSettings,
    BPinE,
    ExactBPinE,
    GridBelief,
    MaximumLikelihood,
    StaticPrior,
)
from ..scenarios import AbstractScenario
from ..simulation import AbstractPlanner
from ._planner_config import _BPINE, FAMILIES, OPTIONS, PlannerConfig, planner_preset

BPINE_BASES = _BPINE


def parse_planner(name: str) -> tuple[str, tuple[str, ...]]:
    """`(base, options)` of a preset name `base+option+...` (`ConfigError` naming what is
    unknown). Kept for the names' readers; `planner_preset` gives the configuration."""
    planner_preset(name)  # refuses what is unknown, with the message of the study's table
    base, *options = name.split("+")
    return (name, ()) if base not in FAMILIES else (base, tuple(options))


def bpine_settings(config, planner: PlannerConfig | tuple[str, ...] = ()) -> dict:
    """B-PinE's keyword settings: the study's (`config`, a `StudyConfig`), then the
    planner's options that are set (a `PlannerConfig`, or `+option` names in turn)."""
    out = {
        "branching_time": config.branching,
        "hedge_memory": float(config.hedge_memory),
        "risk_aversion": float(config.risk_aversion),
        "merge_distance": float(config.merge_distance),
        "representative": config.representative,
        "equilibria": config.equilibria,
        "camera": False,
    }
    if not isinstance(planner, PlannerConfig):
        for option in planner:
            out.update(OPTIONS[option])
        return out
    for key in out:
        value = getattr(planner, key)
        if value is not None:
            out[key] = value
    if isinstance(out["branching_time"], str) and out["branching_time"].isdecimal():
        out["branching_time"] = int(out["branching_time"])
    for key in ("hedge_memory", "risk_aversion", "merge_distance"):
        out[key] = float(out[key])
    return out


def make_planner(
    planner: str | PlannerConfig, scenario: AbstractScenario, model, config
) -> AbstractPlanner | None:
    """The planner `planner` (a preset name, a label of `config.planners`, or a
    `PlannerConfig`) of the study `config` (`None` for GT: the ego then plays the true
    game in the simulator's shared solve, which is exactly the GT planner)."""
    if not isinstance(planner, PlannerConfig):
        planner = config.planner_table.get(planner) or planner_preset(planner)
    name, base = planner.name, planner.base
    samples, hypotheses = config.samples, config.hypotheses
    settings = BeliefSettings(samples=samples, hypotheses=hypotheses)
    if base in BPINE_BASES:
        kw = bpine_settings(config, planner)
        settings = BeliefSettings(
            samples=samples, hypotheses=hypotheses, representative=kw.pop("representative")
        )
        camera = kw.pop("camera")
        if base == "B-PinE":
            perception = _camera(scenario, model, name) if camera else None
            return BPinE(scenario, model, settings, **kw, perception=perception)
        if camera:
            raise ConfigError(f"[study] planners: {name!r}: the exact belief reads no frames")
        cells = planner.exact_grid or config.exact_grid
        noise = planner.exact_noise or config.exact_noise
        grid = GridBelief.from_mixture(scenario.hidden_prior, size=cells)
        return ExactBPinE(scenario, None, settings, **kw, grid=grid, noise=noise)
    steps = planner.mle_steps or config.mle_steps
    build = {
        "GT": lambda: None,
        "B-MAP": lambda: BMAP(scenario, model, settings),
        "R-MLE": lambda: MaximumLikelihood.uniform(scenario, steps=steps),
        "BP-MLE": lambda: MaximumLikelihood.from_prior(scenario, model, steps=steps),
        "St-BP": lambda: StaticPrior(scenario, model),
    }
    return build[base]()


def _camera(scenario, model, name):
    from ..planning import CameraPerception

    try:
        return CameraPerception.from_model(scenario, model)
    except ValueError as err:
        raise ConfigError(f"[study] planners: {name!r}: {err}") from None


def make_planners(scenario: AbstractScenario, model, config) -> dict[str, AbstractPlanner | None]:
    """The study's planners by name, GT first (`StudyConfig.run_planners`)."""
    table = config.planner_table
    return {name: make_planner(table[name], scenario, model, config) for name in table}
