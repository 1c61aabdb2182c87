"""Settings of the Monte Carlo planning study, validated on construction.

A study's configuration is one `[study]` table (TOML or JSON, `load_study_config`), or
keyword arguments of `StudyConfig`. Every key is checked: an unknown key (with the
closest known one suggested), a value of the wrong type or out of range raises a
`ConfigError` naming it.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import equinox as eqx

from ..inference import ConfigError
from ..inference.belief._config_io import build_table, coerce_value, read_config_file
from ._planner_config import PlannerConfig, planner_from_table, planner_preset
from ._table import PLANNERS


class StudyConfig(eqx.Module):
    """What the study runs (defaults: the paper's study, ../shared/reference).

    Attributes:
        trials: Monte Carlo trials (1500 in the paper); every planner plays every trial.
        seed: trial `i`'s initial state and true goals come from `fold_in(seed, i)`
            (`scenario.sample_episode`), and its planners' random numbers from
            `fold_in(seed + 1, i)`, whatever the chunking.
        chunk: the most trials simulated together in lockstep (one work unit: written as
            one file when done, so an interruption loses at most the chunks in flight).
            A smaller study is split so that every worker gets a chunk (`chunk_size`:
            12 trials on 2 workers run as 2 chunks of 6).
        planners: which planners to run: preset names (`PLANNERS`, `"B-PinE-exact"`,
            B-PinE variants such as `"B-PinE+paper"`, `PLANNER_PRESETS`) or
            `PlannerConfig`s (in a file, tables: `[[study.planner]]`), each with its own
            name (`PlannerConfig.name`); a planner's options left unset take the
            settings below. GT is always run: it defines the groups, the collision
            threshold and the relative costs.
        samples, hypotheses: posterior samples per step and k-means clusters of the
            belief planners (1000 and 2).
        branching_time: B-PinE's branching time: "horizon" (the authors'), "divergence"
            or an integer step.
        hedge_memory: B-PinE's `hedge_memory` (0, the paper's planner: cluster shares
            as they are; see `inverse_games.planning.BPinE`).
        risk_aversion: B-PinE's `risk_aversion` (0, the paper's planner: the expected
            cost over the hypotheses; `lambda > 0`: their entropic risk, see
            `inverse_games.planning.BPinE`).
        merge_distance: B-PinE's `merge_distance` (0.1 of the hidden box's diagonal:
            clusters that near the heaviest are one hypothesis; 0 keeps them apart, the
            paper's planner).
        equilibria: B-PinE's `equilibria`, `"observed"` (default: also a chain of
            solves restarted with the ego braking, and the solution whose prediction fits
            the others' observed motion executed) or `"tracked"` (the paper's: the
            equilibrium reached from the warm start).
        representative: B-PinE's hypothesis goals, `"mean"` (the paper's) or
            `"medoid"` of each cluster (`BeliefSettings.representative`).
        exact_grid, exact_noise: the exact-belief planner's grid (cells per axis per
            prior component) and likelihood noise (`ExactBPinE`).
        trial_ids: the trials to run, by index of the randomisation (empty: trials
            `0 .. trials - 1`); `trials` must then be their number. A group study
            (`run_group_study`) sets them to the trials its screening found.
        collision_threshold: the collision threshold (length units); 0 leaves it to
            `threshold` (a group study passes the one of all the trials it screened).
        threshold: with `collision_threshold = 0`: `"reference"` (default) the
            scenario's `reference_threshold`, the paper's rule measured once on
            thousands of trials (where a scenario stores none, the study's own, as
            `"from-gt"`); `"from-gt"` the smallest GT minimum distance of the study's
            own trials (the paper's rule exactly, for a large study: on a few trials it
            moves with them).
        mle_steps: gradient steps per simulation step of R-MLE and BP-MLE (10).
        steps: simulation steps per trial (0: the scenario's `episode_steps`, 76).
        tracking: every vehicle tracks its plan through PID controllers on a lagging,
            saturating bicycle (`simulation.PIDTracking()`, as the paper's CARLA
            study), so the observations carry tracking error; False (default) applies
            the plans' controls as they are.
    """

    trials: int = 1500
    seed: int = 0
    chunk: int = 50
    planners: tuple[str | PlannerConfig, ...] = eqx.field(
        default=PLANNERS, converter=lambda v: _planner_entries(v)
    )
    samples: int = 1000
    hypotheses: int = 2
    branching_time: str = "horizon"
    hedge_memory: float = 0.0
    risk_aversion: float = 0.0
    merge_distance: float = 0.1
    representative: str = "mean"
    equilibria: str = "observed"
    exact_grid: int = 12
    exact_noise: float = 0.01
    mle_steps: int = 10
    steps: int = 0
    trial_ids: tuple[int, ...] = ()
    collision_threshold: float = 0.0
    threshold: str = "reference"
    tracking: bool = False

    def __check_init__(self):
        # One check per group of settings (each names the key it refuses).
        for check in (_check_counts, _check_planners, _check_bpine, _check_threshold):
            check(self)

    @property
    def planner_table(self) -> dict[str, PlannerConfig]:
        """The planners run by name (`PlannerConfig`s): GT first (always included), then
        the paper's in its order, then the others in the order given."""
        given = {c.name: c for c in map(_resolve, self.planners)}
        paper = [p for p in PLANNERS if p in given and p != "GT"]
        order = ["GT"] + paper + [p for p in given if p not in PLANNERS]
        return {name: given[name] if name in given else planner_preset(name) for name in order}

    @property
    def run_planners(self) -> tuple[str, ...]:
        """The names of the planners run, GT first (always included)."""
        return tuple(self.planner_table)

    @property
    def ids(self) -> tuple[int, ...]:
        """The trials' indices in the randomisation."""
        return self.trial_ids if self.trial_ids else tuple(range(self.trials))

    @property
    def branching(self) -> int | str:
        tb = self.branching_time
        return int(tb) if tb.isdecimal() else tb

    def to_dict(self) -> dict:
        out = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name == "planners":  # names stay names, configurations become tables
                v = tuple(p if isinstance(p, str) else p.to_table() for p in v)
            out[f.name] = list(v) if isinstance(v, tuple) else v
        return out


def _check_counts(c: StudyConfig) -> None:
    """The sizes, seeds and steps."""
    for name in ("trials", "chunk", "samples", "hypotheses", "mle_steps", "exact_grid"):
        value = getattr(c, name)
        if not isinstance(value, int) or isinstance(value, bool) or value < 1:
            raise ConfigError(f"[study] {name}: must be a positive integer, got {value!r}")
    for name in ("seed", "steps"):
        value = getattr(c, name)
        if not isinstance(value, int) or isinstance(value, bool) or value < 0:
            raise ConfigError(f"[study] {name}: must be an integer >= 0, got {value!r}")


def _check_planners(c: StudyConfig) -> None:
    """The planners and the belief planners' sample sizes."""
    if not c.planners:
        raise ConfigError("[study] planners: must name at least one planner")
    names = [_resolve(p).name for p in c.planners]
    if len(set(names)) != len(names):
        raise ConfigError(
            f"[study] planners: repeated names in {names} (give each a distinct label)"
        )
    if c.samples < c.hypotheses:
        raise ConfigError(
            f"[study] samples: must be >= hypotheses ({c.hypotheses}), got {c.samples}"
        )


def _check_bpine(c: StudyConfig) -> None:
    """B-PinE's settings and the exact belief's noise."""
    m = c.hedge_memory
    if isinstance(m, bool) or not isinstance(m, int | float) or not 0 <= m < 1:
        raise ConfigError(f"[study] hedge_memory: must be a number in [0, 1), got {m!r}")
    for name in ("risk_aversion", "merge_distance"):
        r = getattr(c, name)
        if isinstance(r, bool) or not isinstance(r, int | float) or not 0 <= r < math.inf:
            raise ConfigError(f"[study] {name}: must be a number >= 0, got {r!r}")
    if c.equilibria not in ("tracked", "observed"):
        raise ConfigError(f"[study] equilibria: 'tracked' or 'observed', got {c.equilibria!r}")
    if c.representative not in ("mean", "medoid"):
        raise ConfigError(f"[study] representative: 'mean' or 'medoid', got {c.representative!r}")
    for name in ("exact_noise",):
        v = getattr(c, name)
        if isinstance(v, bool) or not isinstance(v, int | float) or not v > 0:
            raise ConfigError(f"[study] {name}: must be a positive number, got {v!r}")


def _check_threshold(c: StudyConfig) -> None:
    """The threshold, tracking, trial ids and branching time."""
    t = c.collision_threshold
    if isinstance(t, bool) or not isinstance(t, int | float) or not t >= 0:
        raise ConfigError(f"[study] collision_threshold: must be >= 0, got {t!r}")
    if c.threshold not in ("reference", "from-gt"):
        raise ConfigError(f"[study] threshold: 'reference' or 'from-gt', got {c.threshold!r}")
    if not isinstance(c.tracking, bool):
        raise ConfigError(f"[study] tracking: must be true or false, got {c.tracking!r}")
    ids = c.trial_ids
    if ids:
        if not all(isinstance(i, int) and not isinstance(i, bool) and i >= 0 for i in ids):
            raise ConfigError("[study] trial_ids: must be integers >= 0")
        if len(set(ids)) != len(ids):
            raise ConfigError("[study] trial_ids: repeated trials")
        if c.trials != len(ids):
            raise ConfigError(f"[study] trials: {c.trials}, but trial_ids names {len(ids)} trials")
    tb = c.branching_time
    decimal = isinstance(tb, str) and tb.isascii() and tb.isdecimal()
    if tb not in ("horizon", "divergence") and not decimal:
        raise ConfigError(
            f"[study] branching_time: 'horizon', 'divergence' or a step number, got {tb!r}"
        )


def _planner_entries(value):
    """`planners` as given, with tables (parsed TOML / JSON, `study.json`) made
    `PlannerConfig`s (`planner_from_table`) and a list made a tuple."""
    if not isinstance(value, list | tuple):
        return value  # refused by the checks, naming the field
    where = "[study] planners"
    return tuple(planner_from_table(p, where=where) if isinstance(p, dict) else p for p in value)


def _resolve(planner) -> PlannerConfig:
    """A `planners` entry as a `PlannerConfig` (a name is a preset, `planner_preset`)."""
    if isinstance(planner, PlannerConfig):
        return planner
    return planner_preset(planner)


def study_config_from_dict(data: dict, *, source: str = "config", **overrides) -> StudyConfig:
    """A `StudyConfig` from `{"study": {...}}` (or the bare table), then `overrides`
    (command-line options; `None` values are ignored)."""
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: must be a table")
    table = data.get("study", data) if set(data) <= {"study"} else data
    if set(data) - {"study"} and "study" in data:
        raise ConfigError(f"{source}: unknown table(s) {sorted(set(data) - {'study'})}")
    if not isinstance(table, dict):
        raise ConfigError(f"{source}: [study] must be a table, got {table!r}")
    entries = _planner_tables(dict(table), overrides.get("planners"), source)
    entries.update({k: v for k, v in overrides.items() if v is not None and k != "planners"})
    return build_table(
        StudyConfig, "study", entries, source, lambda f, v: _coerce(f.name, f.default, v, source)
    )


def _planner_tables(table: dict, names, source: str) -> dict:
    """`table` with its `planner` tables (`[[study.planner]]`) joined to `planners`: the
    names first, then the tables (without `planners`, the tables alone). `names` (the
    command line's `--planners`) replace both; a name that is a table's label is that
    table."""
    tables = table.pop("planner", None)
    if tables is not None:
        if isinstance(tables, dict):
            tables = [tables]
        if not isinstance(tables, list) or not all(isinstance(t, dict) for t in tables):
            raise ConfigError(f"{source}: [study] planner: must be tables ([[study.planner]])")
        built = [planner_from_table(t, where=f"{source}: [study] planner") for t in tables]
        given = table.get("planners", [])
        table["planners"] = list(given) + built if isinstance(given, list) else given
    if names is not None:
        labelled = {p.name: p for p in table.get("planners", ()) if isinstance(p, PlannerConfig)}
        table["planners"] = [labelled.get(n, n) for n in names]
    return table


def _coerce(key: str, default: Any, value: Any, source: str) -> Any:
    if key == "branching_time" and isinstance(value, int) and not isinstance(value, bool):
        return str(value)  # a step number, written as a TOML integer
    if key == "planners":
        where = f"{source}: [study] planners"
        if not isinstance(value, list | tuple) or not all(
            isinstance(p, str | dict | PlannerConfig) for p in value
        ):
            raise ConfigError(f"{where}: must be a list of planner names, got {value!r}")
        return tuple(
            planner_from_table(p, where=where) if isinstance(p, dict) else p for p in value
        )
    items = (int, "integers") if key == "trial_ids" else (str, "planner names")
    return coerce_value(f"{source}: [study] {key}", default, value, items=items)


def load_study_config(path: str | Path | None = None, **overrides) -> StudyConfig:
    """Read a `.toml` or `.json` study configuration (`[study]` table) and apply
    `overrides`; without a path, the defaults with `overrides`."""
    if path is None:
        return study_config_from_dict({}, source="options", **overrides)
    data = read_config_file(path)
    return study_config_from_dict(data, source=str(path), **overrides)
