"""Planners as configuration: `PlannerConfig` round-trips through TOML, the preset names
of the stored results and configuration files still load, a `[[study.planner]]` table
names a planner with its own label, unset options take the study's settings, and bad
fields or values are refused naming the field."""

import json
import tomllib
from pathlib import Path

import pytest

from inverse_games.evaluation import (
    PLANNER_PRESETS,
    PlannerConfig,
    StudyConfig,
    load_study_config,
    make_planner,
    planner_from_table,
    planner_preset,
    register_planner_preset,
)
from inverse_games.evaluation._planner_config import OPTIONS
from inverse_games.inference import ConfigError
from inverse_games.planning import BPinE, MaximumLikelihood
from inverse_games.scenarios import Intersection

ROOT = Path(__file__).resolve().parents[2]
HEDGE = PlannerConfig(base="B-PinE", label="B-PinE (hedge)", hedge_memory=0.9)


def _parsed(config: PlannerConfig) -> PlannerConfig:
    (table,) = tomllib.loads(config.to_toml())["study"]["planner"]
    return planner_from_table(table)


@pytest.mark.parametrize(
    "config",
    [
        *PLANNER_PRESETS.values(),
        HEDGE,
        PlannerConfig(base="B-PinE", branching_time=5, risk_aversion=30.0, camera=True),
        PlannerConfig(base="B-PinE-exact", exact_grid=8, exact_noise=0.02, equilibria="tracked"),
        PlannerConfig(base="R-MLE", mle_steps=3),
        planner_preset("B-PinE+nomerge+tracked+divergence+hedge+medoid"),
    ],
    ids=lambda c: c.name,
)
def test_a_planner_round_trips_through_toml(config):
    assert _parsed(config) == config
    assert _parsed(config).name == config.name


def test_every_stored_planner_name_is_a_preset():
    """The names of bench/results/evaluate.json and of the bench's study files."""
    results = json.loads((ROOT / "bench" / "results" / "evaluate.json").read_text())
    names = set()

    def walk(x):
        if isinstance(x, dict):
            names.update(k for k in x if k.startswith(("B-PinE", "B-MAP", "GT", "R-MLE")))
            for v in x.values():
                walk(v)
        elif isinstance(x, list):
            for v in x:
                walk(v)

    walk(results)
    assert len(names) >= 15
    for name in names:
        assert planner_preset(name).name == name
    for path in sorted((ROOT / "bench" / "configs").glob("s1_*.toml")):
        config = load_study_config(path)
        assert config.run_planners[0] == "GT", path


def test_a_preset_name_is_its_options_applied_left_to_right():
    config = planner_preset("B-PinE+paper+medoid")
    expected = {**OPTIONS["paper"], "representative": "medoid"}  # by hand, from the table
    assert config.options() == expected
    assert config.base == "B-PinE" and config.name == "B-PinE+paper+medoid"


def test_a_study_file_names_planners_by_preset_and_by_table(tmp_path):
    path = tmp_path / "study.toml"
    path.write_text(
        '[study]\nplanners = ["GT", "B-PinE+tracked"]\nhedge_memory = 0.5\n\n' + HEDGE.to_toml()
    )
    config = load_study_config(path)
    assert config.run_planners == ("GT", "B-PinE+tracked", "B-PinE (hedge)")
    assert config.planner_table["B-PinE (hedge)"] == HEDGE
    # study.json keeps the table and reads it back (lists as the JSON gives them).
    stored = json.loads(json.dumps(config.to_dict()))
    assert (
        StudyConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in stored.items()})
        == config
    )
    scenario, model = Intersection(), object()
    tracked = make_planner("B-PinE+tracked", scenario, model, config)
    hedge = make_planner("B-PinE (hedge)", scenario, model, config)
    assert isinstance(tracked, BPinE) and isinstance(hedge, BPinE)
    # Unset options are the study's: hedge 0.5 and the observed equilibrium.
    assert (tracked.hedge_memory, tracked.equilibria) == (0.5, "tracked")
    assert (hedge.hedge_memory, hedge.equilibria) == (0.9, "observed")
    assert hedge.merge_distance == config.merge_distance
    mle = make_planner(PlannerConfig(base="R-MLE", mle_steps=3), scenario, model, config)
    assert isinstance(mle, MaximumLikelihood) and mle.config.steps == 3


@pytest.mark.parametrize(
    "table, words",
    [
        ({"base": "B-PinE", "hedge_memory": 1.5}, "hedge_memory: must be a number in [0, 1)"),
        ({"base": "B-PinE", "hedge_memroy": 0.9}, "did you mean 'hedge_memory'"),
        ({"base": "B-PinE", "merge_distance": -1.0}, "merge_distance: must be a number >= 0"),
        ({"base": "B-PinE", "equilibria": "best"}, "equilibria: must be 'tracked' or 'observed'"),
        ({"base": "B-PinE", "branching_time": "soon"}, "branching_time: must be 'horizon'"),
        ({"base": "B-PinE", "mle_steps": 3}, "mle_steps: B-PinE takes no mle_steps"),
        ({"base": "B-MAP", "camera": True}, "camera: B-MAP takes no camera"),
        ({"base": "R-MLE", "mle_steps": 0}, "mle_steps: must be a positive integer"),
        ({"base": "Oracle"}, "base: [study] planners: unknown planner 'Oracle'"),
        ({"base": "B-PinE", "label": "a,b"}, "label: must be a name without commas"),
        ("B-PinE", "must be a preset name or a table"),
    ],
)
def test_bad_planner_fields_are_refused_naming_the_field(table, words):
    with pytest.raises(ConfigError) as err:
        planner_from_table(table)
    assert words in str(err.value)


def test_bad_tables_in_a_study_file_name_the_file(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text('[study]\nplanners = ["GT"]\n\n[[study.planner]]\nrisk_aversion = -2\n')
    with pytest.raises(ConfigError, match=r"bad\.toml: \[study\] planner: .*risk_aversion"):
        load_study_config(path)
    path.write_text(
        '[study]\n[[study.planner]]\nbase = "B-PinE"\n[[study.planner]]\nbase = "B-PinE"\n'
    )
    with pytest.raises(ConfigError, match="repeated names"):
        load_study_config(path)


def test_a_registered_preset_is_a_planner_name():
    mine = register_planner_preset("B-PinE (mine)", PlannerConfig(risk_aversion=10.0))
    try:
        assert planner_preset("B-PinE (mine)") == mine and mine.name == "B-PinE (mine)"
        assert StudyConfig(planners=("GT", "B-PinE (mine)")).run_planners[-1] == "B-PinE (mine)"
        with pytest.raises(ValueError, match="taken"):
            register_planner_preset("B-PinE (mine)", PlannerConfig(risk_aversion=20.0))
    finally:
        del PLANNER_PRESETS["B-PinE (mine)"]


def test_a_planner_config_makes_its_planner():
    planner = HEDGE.make(Intersection(), object())
    assert isinstance(planner, BPinE) and planner.hedge_memory == 0.9
    assert PlannerConfig(base="GT").make(Intersection(), None) is None
