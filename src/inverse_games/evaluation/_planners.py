"""The study's planners by name, and the names of B-PinE's variants.

A planner name is one of `PLANNERS` (the paper's six), `"B-PinE-exact"` (B-PinE with
the exact belief, `inverse_games.planning.ExactBPinE`), or a B-PinE name followed by
options, each after a `+`:

- `+paper`: the paper's planner (full-horizon branching, cluster means, no hedge memory);
- `+divergence` / `+horizon`: branching when the predicted plans part / at the horizon;
- `+hedge`: `hedge_memory = 0.9` (a hedge fades instead of vanishing);
- `+nomerge`: `merge_distance = 0` (clusters near the heaviest are kept apart, as in
  the paper; the default merges them, see `BPinE.merge_distance`);
- `+risk`: `risk_aversion = RISK` (the entropic risk over the hypotheses instead of their
  expected cost);
- `+medoid` / `+mean`: cluster medoids / means as the hypotheses' goals;
- `+observed` / `+tracked`: the equilibrium the others' observed motion fits / the one
  tracked from the warm start (`BPinE.equilibria`);
- `+camera`: B-PinE with the ego's camera (`CameraPerception`): every step's frame and
  its features go to the belief with the window (a run with the image modality).

Options apply left to right over the study's B-PinE settings (`StudyConfig`), so
`"B-PinE+paper+medoid"` is the paper's planner with medoids. Names are plain text in
`trials.csv` (no commas).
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
from ._table import PLANNERS

BPINE_BASES = ("B-PinE", "B-PinE-exact")
RISK = 30.0  # `+risk`'s risk aversion (1 / cost units)
OPTIONS = {
    "paper": {
        "branching_time": "horizon",
        "hedge_memory": 0.0,
        "risk_aversion": 0.0,
        "merge_distance": 0.0,
        "representative": "mean",
        "equilibria": "tracked",
    },
    "divergence": {"branching_time": "divergence"},
    "horizon": {"branching_time": "horizon"},
    "hedge": {"hedge_memory": 0.9},
    "risk": {"risk_aversion": RISK},
    "nomerge": {"merge_distance": 0.0},
    "medoid": {"representative": "medoid"},
    "mean": {"representative": "mean"},
    "observed": {"equilibria": "observed"},
    "tracked": {"equilibria": "tracked"},
    "camera": {"camera": True},
}


def parse_planner(name: str) -> tuple[str, tuple[str, ...]]:
    """`(base, options)` of a planner name; `ConfigError` naming what is unknown."""
    if not isinstance(name, str) or not name:
        raise ConfigError(f"[study] planners: a planner name must be a string, got {name!r}")
    base, *options = name.split("+")
    known = PLANNERS + ("B-PinE-exact",)
    if base not in known:
        raise ConfigError(f"[study] planners: unknown planner {base!r} (known: {list(known)})")
    if options and base not in BPINE_BASES:
        raise ConfigError(f"[study] planners: {name!r}: only B-PinE takes +options")
    bad = [o for o in options if o not in OPTIONS]
    if bad:
        raise ConfigError(
            f"[study] planners: {name!r}: unknown option(s) {bad} (known: {sorted(OPTIONS)})"
        )
    return base, tuple(options)


def bpine_settings(config, options: tuple[str, ...]) -> dict:
    """B-PinE's keyword settings: the study's, then each option in turn."""
    out = {
        "branching_time": config.branching,
        "hedge_memory": float(config.hedge_memory),
        "risk_aversion": float(config.risk_aversion),
        "merge_distance": float(config.merge_distance),
        "representative": config.representative,
        "equilibria": config.equilibria,
        "camera": False,
    }
    for option in options:
        out.update(OPTIONS[option])
    return out


def make_planner(name: str, scenario: AbstractScenario, model, config) -> AbstractPlanner | None:
    """The planner called `name` (`None` for GT: the ego then plays the true game in the
    simulator's shared solve, which is exactly the GT planner)."""
    base, options = parse_planner(name)
    settings = BeliefSettings(samples=config.samples, hypotheses=config.hypotheses)
    if base in BPINE_BASES:
        kw = bpine_settings(config, options)
        settings = BeliefSettings(
            samples=config.samples,
            hypotheses=config.hypotheses,
            representative=kw.pop("representative"),
        )
        camera = kw.pop("camera")
        if base == "B-PinE":
            return BPinE(
                scenario,
                model,
                settings,
                **kw,
                perception=_camera(scenario, model, name) if camera else None,
            )
        if camera:
            raise ConfigError(f"[study] planners: {name!r}: the exact belief reads no frames")
        grid = GridBelief.from_mixture(scenario.hidden_prior, size=config.exact_grid)
        return ExactBPinE(scenario, None, settings, **kw, grid=grid, noise=config.exact_noise)
    build = {
        "GT": lambda: None,
        "B-MAP": lambda: BMAP(scenario, model, settings),
        "R-MLE": lambda: MaximumLikelihood.uniform(scenario, steps=config.mle_steps),
        "BP-MLE": lambda: MaximumLikelihood.from_prior(scenario, model, steps=config.mle_steps),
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
    return {name: make_planner(name, scenario, model, config) for name in config.run_planners}
