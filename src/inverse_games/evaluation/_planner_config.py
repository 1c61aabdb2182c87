"""A study's planners as configuration: `PlannerConfig`, and named presets of it.

A planner of the study is a `PlannerConfig`: its family (`base`), the label it has in
the study's tables (`trials.csv`, `summary.json`), and its options as typed fields. An
option left `None` takes the study's value (`StudyConfig.branching_time`,
`merge_distance`, ..., `mle_steps`, `exact_grid`, `exact_noise`), so one `[study]`
setting changes every planner of the family at once; a field that is set overrides it
for this planner only.

A planner is named by a preset (`PLANNER_PRESETS`): the seven families by their names,
and B-PinE's variants `"B-PinE+OPTION"` with the options below. A name that joins
several options, `"B-PinE+nomerge+tracked+hedge"`, is the preset of the options applied
left to right (the names of bench/results/evaluate.json and of older study folders).
In a `[study]` table a planner is a preset name, or a table of fields whose `base` is a
preset name (its fields, then the table's)::

    [[study.planner]]
    base = "B-PinE"
    label = "B-PinE (hedge)"
    hedge_memory = 0.9

Which to use: `"B-PinE"` (the library's default: clusters near the heaviest merged, the
equilibrium that fits the observed motion executed), `"B-PinE+paper"` (the paper's
planner, to reproduce it), `"B-PinE+tracked"` (one solve per step instead of two, at
three times the S1 collisions, docs/reproduction.md), `"B-PinE+camera"` (a run with the
image modality) and `"B-PinE-exact"` (the exact belief: what is left of B-PinE's
failures is the planner's). The other options lost on the S1 study's trials
(docs/reproduction.md, "Variants of the paper's B-PinE": `+divergence`, `+hedge`,
`+medoid`, `+risk` all collided more than B-PinE) and stay for other scenarios, where a
hedge that fades or a risk-averse objective can matter:

- `+paper`: full-horizon branching, no merge, no hedge memory, no risk aversion, cluster
  means, the tracked equilibrium;
- `+divergence` / `+horizon`: `branching_time`;
- `+hedge`: `hedge_memory = 0.9`; `+risk`: `risk_aversion = RISK`;
- `+nomerge`: `merge_distance = 0`;
- `+medoid` / `+mean`: `representative`;
- `+observed` / `+tracked`: `equilibria`;
- `+camera`: `camera = True`.
"""

from __future__ import annotations

import dataclasses
import difflib
import json
import math

import equinox as eqx

from ..inference import ConfigError

FAMILIES: tuple[str, ...] = ("GT", "B-PinE", "B-MAP", "R-MLE", "BP-MLE", "St-BP", "B-PinE-exact")
"""The planner families (`PlannerConfig.base`): the paper's six and the exact-belief
B-PinE (`inverse_games.planning.ExactBPinE`)."""

_BPINE = ("B-PinE", "B-PinE-exact")
TAKES: dict[str, tuple[str, ...]] = {
    "branching_time": _BPINE,
    "merge_distance": _BPINE,
    "hedge_memory": _BPINE,
    "risk_aversion": _BPINE,
    "equilibria": _BPINE,
    "representative": _BPINE,
    "camera": ("B-PinE",),
    "mle_steps": ("R-MLE", "BP-MLE"),
    "exact_grid": ("B-PinE-exact",),
    "exact_noise": ("B-PinE-exact",),
}
"""The families that take each option."""

RISK = 30.0  # `+risk`'s risk aversion (1 / cost units)
OPTIONS: dict[str, dict[str, object]] = {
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
"""The fields each `+option` of a B-PinE preset name sets."""


def _number(value, low: float, high: float = math.inf, *, closed_high: bool = False) -> bool:
    if isinstance(value, bool) or not isinstance(value, int | float):
        return False
    return low <= value <= high if closed_high else low <= value < high


class PlannerConfig(eqx.Module):
    """One planner of a study (see the module).

    Attributes:
        base: its family, one of `FAMILIES`.
        label: its name in the study's tables (no commas); `""`: `name` makes one from
            the base and the fields set.
        branching_time: B-PinE's `branching_time`: `"horizon"`, `"divergence"` or a step
            number (`BPinE`).
        merge_distance: B-PinE's `merge_distance` (>= 0, of the hidden box's diagonal).
        hedge_memory: B-PinE's `hedge_memory`, in `[0, 1)`.
        risk_aversion: B-PinE's `risk_aversion` (>= 0, 1 / cost units).
        equilibria: B-PinE's `equilibria`, `"observed"` or `"tracked"`.
        representative: the hypotheses' goals, `"mean"` or `"medoid"` of each cluster.
        camera: B-PinE reads the ego's camera (`CameraPerception`; a run with the image
            modality).
        mle_steps: R-MLE's and BP-MLE's gradient steps per simulation step (>= 1).
        exact_grid, exact_noise: the exact belief's grid cells per axis per prior
            component (>= 1) and likelihood noise (> 0).

    Every option but `camera` is `None` by default: the study's value.
    """

    base: str = "B-PinE"
    label: str = ""
    branching_time: int | str | None = None
    merge_distance: float | None = None
    hedge_memory: float | None = None
    risk_aversion: float | None = None
    equilibria: str | None = None
    representative: str | None = None
    camera: bool = False
    mle_steps: int | None = None
    exact_grid: int | None = None
    exact_noise: float | None = None

    def __check_init__(self):
        if self.base not in FAMILIES:
            raise ConfigError(
                f"planner base: unknown planner {self.base!r} (known: {list(FAMILIES)})"
            )
        if not isinstance(self.label, str) or "," in self.label or "\n" in self.label:
            raise ConfigError(f"planner label: must be a name without commas, got {self.label!r}")
        for key, value in self.options().items():
            if self.base not in TAKES[key]:
                why = f"an option of {', '.join(TAKES[key])}"
                if key == "camera" and self.base == "B-PinE-exact":
                    why = "the exact belief reads no frames"
                raise ConfigError(
                    f"planner {self.name!r}: {key}: {self.base} takes no {key} ({why})"
                )
            problem = _check_option(key, value)
            if problem:
                raise ConfigError(f"planner {self.name!r}: {key}: {problem}, got {value!r}")

    def options(self) -> dict[str, object]:
        """The options set (not `None`, and `camera` when true), by field name."""
        out = {}
        for key in TAKES:
            value = getattr(self, key)
            if value is not None and not (key == "camera" and value is False):
                out[key] = value
        return out

    @property
    def name(self) -> str:
        """Its name in the tables: `label`, else the base and the options set,
        `"B-PinE+hedge_memory=0.9"`."""
        if self.label:
            return self.label
        return self.base + "".join(f"+{k}={v}" for k, v in self.options().items())

    def make(self, scenario, model, study=None):
        """The planner (`inverse_games.simulation.AbstractPlanner`; `None` for GT) for
        `scenario` with the belief `model`, its unset options taken from `study` (a
        `StudyConfig`; default `StudyConfig()`). See `make_planner`."""
        from ._config import StudyConfig  # the study's settings import this module
        from ._planners import make_planner

        return make_planner(self, scenario, model, StudyConfig() if study is None else study)

    def to_table(self) -> dict[str, object]:
        """The fields that differ from the defaults (a TOML / JSON table;
        `planner_from_table` reads it back)."""
        out = {"base": self.base}
        if self.label:
            out["label"] = self.label
        return {**out, **self.options()}

    def to_toml(self, header: str = "[[study.planner]]") -> str:
        """The table as TOML text under `header`."""
        lines = [header] + [f"{k} = {_toml_value(v)}" for k, v in self.to_table().items()]
        return "\n".join(lines) + "\n"


def _check_option(key: str, value) -> str | None:
    """What is wrong with an option's value, in words (`None`: nothing)."""
    if key == "branching_time":
        if isinstance(value, str) and value.isascii() and value.isdecimal():
            return None  # a step number, as `StudyConfig.branching_time` writes it
        if value in ("horizon", "divergence") or (
            isinstance(value, int) and not isinstance(value, bool) and value >= 0
        ):
            return None
        return "must be 'horizon', 'divergence' or a step number"
    if key == "hedge_memory":
        return None if _number(value, 0.0, 1.0) else "must be a number in [0, 1)"
    if key in ("merge_distance", "risk_aversion"):
        return None if _number(value, 0.0) else "must be a number >= 0"
    if key == "exact_noise":
        ok = _number(value, 0.0) and value > 0
        return None if ok else "must be a positive number"
    if key in ("mle_steps", "exact_grid"):
        ok = isinstance(value, int) and not isinstance(value, bool) and value >= 1
        return None if ok else "must be a positive integer"
    if key == "equilibria":
        return None if value in ("tracked", "observed") else "must be 'tracked' or 'observed'"
    if key == "representative":
        return None if value in ("mean", "medoid") else "must be 'mean' or 'medoid'"
    if key == "camera":
        return None if isinstance(value, bool) else "must be true or false"
    return "unknown option"  # pragma: no cover - TAKES lists every option


def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else str(value)
    return json.dumps(value)  # strings (a JSON string is a TOML basic string) and ints


PLANNER_PRESETS: dict[str, PlannerConfig] = {
    **{base: PlannerConfig(base=base) for base in FAMILIES},  # named by `name`
    **{
        f"B-PinE+{option}": PlannerConfig(base="B-PinE", label=f"B-PinE+{option}", **fields)
        for option, fields in OPTIONS.items()
    },
}
"""Named planners: every family, and B-PinE with each `+option` (see the module)."""


def register_planner_preset(name: str, config: PlannerConfig) -> PlannerConfig:
    """Name `config` (a study's `planners` may then give `name`); returns it with that
    label. A name taken by another configuration is refused."""
    if not isinstance(config, PlannerConfig):
        raise TypeError(f"register_planner_preset: {config!r} is not a PlannerConfig")
    named = dataclasses.replace(config, label=name)
    if PLANNER_PRESETS.get(name, named) != named:
        raise ValueError(f"register_planner_preset: the name {name!r} is taken")
    PLANNER_PRESETS[name] = named
    return named


def planner_preset(name: str) -> PlannerConfig:
    """The planner called `name`: a preset, or a family with `+option`s applied left to
    right (labelled `name`). `ConfigError` naming what is unknown."""
    if not isinstance(name, str) or not name:
        raise ConfigError(f"[study] planners: a planner name must be a string, got {name!r}")
    if name in PLANNER_PRESETS:
        return PLANNER_PRESETS[name]
    base, *options = name.split("+")
    if base not in FAMILIES:
        close = [p for p in PLANNER_PRESETS if p.lower() == name.lower()]
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise ConfigError(
            f"[study] planners: unknown planner {base!r}{hint} (known: {list(FAMILIES)})"
        )
    if options and base not in _BPINE:
        raise ConfigError(f"[study] planners: {name!r}: only B-PinE takes +options")
    bad = [o for o in options if o not in OPTIONS]
    if bad:
        raise ConfigError(
            f"[study] planners: {name!r}: unknown option(s) {bad} (known: {sorted(OPTIONS)})"
        )
    fields = {}
    for option in options:
        fields.update(OPTIONS[option])
    try:
        return PlannerConfig(base=base, label=name, **fields)
    except ConfigError as err:
        raise ConfigError(f"[study] planners: {err}") from None


def planner_from_table(table: dict, *, where: str = "[study] planner") -> PlannerConfig:
    """A `PlannerConfig` from a parsed TOML / JSON table: `base` a preset name (default
    `"B-PinE"`; its fields first), then the table's other keys, each a field of
    `PlannerConfig`. `ConfigError` starting with `where` naming a bad key or value."""
    if not isinstance(table, dict):
        raise ConfigError(f"{where}: must be a preset name or a table, got {table!r}")
    entries = dict(table)
    base = entries.pop("base", "B-PinE")
    try:
        start = planner_preset(base)
    except ConfigError as err:
        raise ConfigError(f"{where}: base: {err}") from None
    fields = {f.name for f in dataclasses.fields(PlannerConfig)} - {"base"}
    unknown = sorted(set(entries) - fields)
    if unknown:
        close = difflib.get_close_matches(unknown[0], sorted(fields), n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise ConfigError(f"{where}: unknown key {unknown[0]!r}{hint} (known: {sorted(fields)})")
    # Another field than the preset's: no longer that preset, so its label goes too.
    entries.setdefault("label", "" if entries else start.label)
    try:
        return dataclasses.replace(start, **entries)
    except ConfigError as err:
        raise ConfigError(f"{where}: {err}") from None
