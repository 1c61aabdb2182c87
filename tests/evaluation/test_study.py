"""The study runner: interruption and resume, refusals, the run's scenario, configuration
validation, and the summary against the trial table.

One tiny study of the pretrained intersection run (`CONFIG`: 3 trials in chunks of 2,
GT and B-MAP, 20 steps) is run once, uninterrupted, as the module's reference; the other
tests copy its folder or compare with it. `run_chunk` is wrapped (`ChunkSpy`) to count
which chunks are computed and to interrupt a run.
"""

import csv
import hashlib
import json
import math
import shutil

import jax

jax.config.update("jax_enable_x64", True)

import pytest  # noqa: E402
from scipy.stats import binomtest  # noqa: E402

import inverse_games.evaluation._chunk as _chunk  # noqa: E402
import inverse_games.evaluation._study as _study  # noqa: E402
from inverse_games.evaluation import (  # noqa: E402
    StudyConfig,
    StudyError,
    finish_study,
    load_study_config,
    read_trials_csv,
    run_study,
    study_config_from_dict,
    write_trials_csv,
)
from inverse_games.inference import (  # noqa: E402
    ConfigError,
    RunError,
    TrainedRun,
    load_run,
    pretrained,
)

# `threshold="from-gt"`: the paper's rule on the study's own trials, which the summary
# checks recompute (the stored reference threshold is tested on its own below).
BASE = {
    "trials": 3,
    "chunk": 2,
    "steps": 20,
    "planners": ("GT", "B-MAP"),
    "samples": 50,
    "threshold": "from-gt",
}
CONFIG = StudyConfig(**BASE)
REAL_RUN_CHUNK = _study.run_chunk


class ChunkSpy:
    """Stands in for `run_chunk`: records the chunk indices asked for, raises
    `KeyboardInterrupt` at call number `interrupt_at` (1-based) before computing it, or
    fails at any call with `forbid`."""

    def __init__(self, interrupt_at=None, forbid=False):
        self.calls, self.interrupt_at, self.forbid = [], interrupt_at, forbid

    def __call__(self, scenario, model, config, index, progress=None):
        assert not self.forbid, f"chunk {index} computed"
        self.calls.append(index)
        if len(self.calls) == self.interrupt_at:
            raise KeyboardInterrupt
        return REAL_RUN_CHUNK(scenario, model, config, index, progress)


@pytest.fixture(scope="module")
def run():
    return pretrained()


@pytest.fixture(scope="module")
def reference(run, tmp_path_factory):
    """The uninterrupted study: its folder and summary."""
    out = tmp_path_factory.mktemp("study") / "reference"
    spy = ChunkSpy()
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(_study, "run_chunk", spy)
        summary = run_study(run, out, CONFIG, progress=False).summary
    assert spy.calls == [0, 1]
    return out, summary


def _copy(reference, tmp_path):
    return shutil.copytree(reference[0], tmp_path / "study")


def _spy(monkeypatch, **kw):
    spy = ChunkSpy(**kw)
    monkeypatch.setattr(_study, "run_chunk", spy)
    return spy


def _sha256(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


# ---- interruption and resume ----------------------------------------------------------------
def test_interrupted_study_resumes_to_the_same_table(run, reference, tmp_path, monkeypatch):
    ref, ref_summary = reference
    out = tmp_path / "study"
    spy = _spy(monkeypatch, interrupt_at=2)  # Ctrl-C as the second chunk starts
    with pytest.raises(KeyboardInterrupt):
        run_study(run, out, CONFIG, progress=False)
    assert spy.calls == [0, 1]
    info = json.loads((out / "study.json").read_text())
    assert list(info["chunks"]) == ["0"]
    entry = info["chunks"]["0"]
    assert entry["file"] == "chunks/chunk-00000.csv"
    assert entry["sha256"] == _sha256(out / entry["file"])
    assert set(entry["seconds"]) == {"GT", "B-MAP"}
    assert [p.name for p in (out / "chunks").iterdir()] == ["chunk-00000.csv"]
    assert not (out / "trials.csv").exists() and not (out / "summary.json").exists()
    with pytest.raises(StudyError, match=r"chunks \[1\] are not done"):
        finish_study(out)

    spy = _spy(monkeypatch)
    summary = run_study(run, out, CONFIG, progress=False).summary
    assert spy.calls == [1]  # chunk 0 was kept, not recomputed
    assert (out / "trials.csv").read_bytes() == (ref / "trials.csv").read_bytes()
    for name in ("chunk-00000.csv", "chunk-00001.csv"):
        assert (out / "chunks" / name).read_bytes() == (ref / "chunks" / name).read_bytes()
    assert summary == ref_summary
    assert json.loads((out / "summary.json").read_text()) == json.loads(
        (ref / "summary.json").read_text()
    )
    # A finished study run again computes nothing and gives the same summary.
    spy = _spy(monkeypatch)
    assert run_study(run, out, CONFIG, progress=False).summary == ref_summary
    assert spy.calls == []


def test_reference_study_has_every_trial_once_per_planner(reference):
    ref, _ = reference
    rows = read_trials_csv(ref / "trials.csv")
    # The padded fourth trial of the last chunk is dropped.
    assert sorted((r["planner"], r["trial"]) for r in rows) == sorted(
        (p, t) for p in ("GT", "B-MAP") for t in range(3)
    )
    for r in rows:
        assert r["group"] in ("S1", "S2", "S3")
        assert math.isfinite(r["min_distance"]) and r["min_distance"] > 0
    gt = {r["trial"]: r for r in rows if r["planner"] == "GT"}
    for r in rows:
        assert r["group"] == gt[r["trial"]]["group"]  # a trial's group is its GT run's
        expected = r["ego_cost"] - gt[r["trial"]]["ego_cost"]
        assert r["relative_cost"] == pytest.approx(expected, abs=1e-12)
    assert all(r["relative_cost"] == 0.0 for r in gt.values())
    for name in ("table.md", "summary.json", "study.json"):
        assert (ref / name).is_file()


def test_the_progress_bar_counts_every_simulation_step(
    run, reference, tmp_path, capsys, monkeypatch
):
    # Chunk 1 left to do: the bar starts at chunk 0's 2 planners x 20 steps and moves
    # step by step to the study's 2 chunks x 40.
    out = _copy(reference, tmp_path)
    info = json.loads((out / "study.json").read_text())
    del info["chunks"]["1"]
    (out / "study.json").write_text(json.dumps(info))
    bars, real_bar = [], _study.progress_bar

    def recording_bar(*args, **kwargs):
        bar = real_bar(*args, **kwargs)
        counts = [bar.n]
        update = bar.update
        bar.update = lambda n=1: (update(n), counts.append(bar.n))
        bars.append((bar, counts))
        return bar

    monkeypatch.setattr(_study, "progress_bar", recording_bar)
    run_study(run, out, CONFIG, progress=True)
    ((bar, counts),) = bars
    assert bar.total == 80 and counts == list(range(40, 81))  # one step at a time
    assert "study: 3 trials x 2 planners" in capsys.readouterr().err


@pytest.mark.parametrize("damage", ["edited", "deleted"])
def test_a_corrupt_chunk_file_is_recomputed(run, reference, tmp_path, monkeypatch, damage):
    out = _copy(reference, tmp_path)
    chunk = out / "chunks" / "chunk-00001.csv"
    if damage == "edited":  # still a valid table, but not the one recorded
        rows = read_trials_csv(chunk)
        rows[0]["min_distance"] += 1.0
        write_trials_csv(chunk, rows)
    else:
        chunk.unlink()
    spy = _spy(monkeypatch)
    run_study(run, out, CONFIG, progress=False)
    assert spy.calls == [1]
    assert (out / "trials.csv").read_bytes() == (reference[0] / "trials.csv").read_bytes()
    info = json.loads((out / "study.json").read_text())
    assert info["chunks"]["1"]["sha256"] == _sha256(chunk)


# ---- refusals ------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("change", "words"),
    [
        ({"seed": 1}, "seed: 0 -> 1"),
        ({"steps": 21}, "steps: 20 -> 21"),
        ({"planners": ("GT",)}, "planners: ['B-MAP', 'GT'] -> ['GT']"),
        ({"samples": 60}, "samples: 50 -> 60"),
    ],
)
def test_resuming_with_another_config_is_refused(
    run, reference, tmp_path, monkeypatch, change, words
):
    out = _copy(reference, tmp_path)
    before = (out / "study.json").read_bytes()
    _spy(monkeypatch, forbid=True)
    with pytest.raises(StudyError) as err:
        run_study(run, out, StudyConfig(**{**BASE, **change}), progress=False)
    message = str(err.value)
    assert words in message and "study.json" in message
    assert (out / "study.json").read_bytes() == before  # nothing was touched


def test_a_study_made_before_a_setting_existed_resumes_with_its_old_value(
    run, reference, tmp_path, monkeypatch
):
    """A study folder whose settings lack a B-PinE setting added later (it ran B-PinE
    without cluster merging) resumes with that setting's old value, not with the new
    default, which would be another planner."""
    out = _copy(reference, tmp_path)
    info = json.loads((out / "study.json").read_text())
    del info["settings"]["config"]["merge_distance"]
    (out / "study.json").write_text(json.dumps(info))
    _spy(monkeypatch, forbid=True)
    with pytest.raises(StudyError, match=r"merge_distance: 0\.0 -> 0\.1"):
        run_study(run, out, CONFIG, progress=False)
    old = StudyConfig(**{**BASE, "merge_distance": 0.0})
    assert run_study(run, out, old, progress=False).summary == reference[1]


def test_resuming_with_another_model_is_refused(run, reference, tmp_path, monkeypatch):
    out = _copy(reference, tmp_path)
    info = {**run.info, "model": {**run.info["model"], "sha256": "0" * 64}}
    other = TrainedRun(
        tmp_path / "other-run", info, run.scenario, run.model, run.model_config, run.train_config
    )
    _spy(monkeypatch, forbid=True)
    with pytest.raises(StudyError, match="belief model: run .* -> .*other-run"):
        run_study(other, out, CONFIG, progress=False)


@pytest.mark.parametrize("text", ['{"settings": {', "[]", '{"settings": {}}', '"study"'])
def test_a_corrupt_study_file_gives_a_clear_error(run, reference, tmp_path, monkeypatch, text):
    out = _copy(reference, tmp_path)
    (out / "study.json").write_text(text)
    _spy(monkeypatch, forbid=True)
    with pytest.raises(StudyError, match=r"study\.json: not a study file"):
        run_study(run, out, CONFIG, progress=False)
    with pytest.raises(StudyError, match=r"study\.json: not a study file"):
        finish_study(out)


def test_finish_study_needs_a_study_folder(tmp_path):
    with pytest.raises(StudyError, match="no study.json"):
        finish_study(tmp_path)


# A run of another scenario is studied with that scenario's hooks
# (tests/evaluation/test_own_scenario.py: the README's `Line` through `evaluate`).


def test_a_missing_run_folder_gives_a_clear_run_error(tmp_path):
    with pytest.raises(RunError, match="no such run folder") as err:
        load_run(tmp_path / "nowhere")
    assert str(tmp_path / "nowhere") in str(err.value)
    (tmp_path / "empty").mkdir()
    with pytest.raises(RunError, match=r"run\.json: missing"):
        load_run(tmp_path / "empty")


# ---- configuration --------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("data", "words"),
    [
        ({"study": {"trails": 3}}, "unknown key 'trails'; did you mean 'trials'?"),
        ({"chunks": 3}, "unknown key 'chunks'; did you mean 'chunk'?"),
        ({"study": {"trials": "3"}}, "[study] trials: must be an integer, got '3'"),
        ({"study": {"trials": 3.0}}, "[study] trials: must be an integer"),
        ({"study": {"seed": True}}, "[study] seed: must be an integer, got True"),
        ({"study": {"planners": "GT"}}, "[study] planners: must be a list of planner names"),
        ({"study": {"planners": ["GT", "B-PINE"]}}, "[study] planners: unknown planner 'B-PINE'"),
        ({"study": {"planners": []}}, "[study] planners: must name at least one planner"),
        ({"study": {"planners": ["GT", "GT"]}}, "[study] planners: repeated names"),
        ({"study": {"trials": 0}}, "[study] trials: must be a positive integer, got 0"),
        ({"study": {"chunk": -2}}, "[study] chunk: must be a positive integer"),
        ({"study": {"steps": -1}}, "[study] steps: must be an integer >= 0"),
        ({"study": {"branching_time": "sometimes"}}, "[study] branching_time"),
        ({"study": {"branching_time": 2.5}}, "[study] branching_time: must be a string"),
        ({"study": {"hedge_memory": 1.0}}, "[study] hedge_memory: must be a number in [0, 1)"),
        ({"study": {"hedge_memory": "0.9"}}, "[study] hedge_memory: must be a number"),
        ({"study": {"merge_distance": -0.1}}, "[study] merge_distance: must be a number >= 0"),
        ({"study": {"risk_aversion": -1}}, "[study] risk_aversion: must be a number >= 0"),
        ({"study": {"equilibria": "best"}}, "[study] equilibria: 'tracked' or 'observed'"),
        ({"study": {}, "train": {}}, "unknown table(s) ['train']"),
    ],
)
def test_bad_study_configs_name_the_key(data, words):
    with pytest.raises(ConfigError) as err:
        study_config_from_dict(data, source="my.toml")
    message = str(err.value)
    assert words in message and message.startswith("my.toml: ")


def test_study_config_from_a_table_and_overrides():
    config = study_config_from_dict(
        {"study": {"trials": 3, "planners": ["GT", "B-PinE"], "branching_time": 5}},
        trials=None,  # a command-line option not given
        chunk=4,
    )
    assert config == StudyConfig(trials=3, chunk=4, planners=("GT", "B-PinE"), branching_time="5")
    assert config.branching == 5 and config.run_planners == ("GT", "B-PinE")
    assert study_config_from_dict({"trials": 7}).trials == 7  # the bare table
    # GT is always run, first, whatever the list says.
    assert StudyConfig(planners=("St-BP", "B-MAP")).run_planners == ("GT", "B-MAP", "St-BP")
    with pytest.raises(ConfigError, match="unknown key 'chunkk'; did you mean 'chunk'"):
        study_config_from_dict({}, chunkk=3)
    with pytest.raises(ConfigError, match=r"\[study\] trials: must be a positive integer"):
        StudyConfig(trials=0)


def test_load_study_config_reads_toml_and_json(tmp_path):
    toml = tmp_path / "study.toml"
    toml.write_text('[study]\ntrials = 3\nchunk = 2\nplanners = ["GT", "B-MAP"]\n')
    json_file = tmp_path / "study.json"
    json_file.write_text(
        json.dumps({"study": {"trials": 3, "chunk": 2, "planners": ["GT", "B-MAP"]}})
    )
    expected = StudyConfig(trials=3, chunk=2, planners=("GT", "B-MAP"))
    assert load_study_config(toml) == expected
    assert load_study_config(json_file) == expected
    assert load_study_config(toml, steps=20).steps == 20
    assert load_study_config(None, trials=5) == StudyConfig(trials=5)
    bad = tmp_path / "bad.toml"
    bad.write_text("[study]\ntrails = 3\n")
    with pytest.raises(ConfigError, match=f"{bad}: .*'trails'; did you mean 'trials'"):
        load_study_config(bad)
    bad.write_text("[study\n")
    with pytest.raises(ConfigError, match=f"{bad}: not valid TOML"):
        load_study_config(bad)
    with pytest.raises(ConfigError, match="no such configuration file"):
        load_study_config(tmp_path / "missing.toml")
    other = tmp_path / "study.yaml"
    other.write_text("study: {}\n")
    with pytest.raises(ConfigError, match=r"\.toml or \.json"):
        load_study_config(other)


# ---- the summary against the table ---------------------------------------------------------
def _check_summary_against_csv(folder):
    """Recompute the collision threshold, counts, rates and Wilson intervals from
    trials.csv (stdlib csv, scipy's Wilson interval) and compare with summary.json."""
    with open(folder / "trials.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    summary = json.loads((folder / "summary.json").read_text())
    threshold = min(float(r["min_distance"]) for r in rows if r["planner"] == "GT")
    for r in rows:
        assert r["collision"] == ("1" if float(r["min_distance"]) < threshold else "0")
    cells = {(r["group"], r["planner"]) for r in rows}
    assert {(g, p) for g in summary for p in summary[g]} == cells
    collisions = 0
    for group, planner in cells:
        sel = [
            float(r["min_distance"]) for r in rows if (r["group"], r["planner"]) == (group, planner)
        ]
        n, k = len(sel), sum(d < threshold for d in sel)
        collisions += k
        s = summary[group][planner]
        assert (s["trials"], s["collisions"]) == (n, k)
        assert s["rate"] == pytest.approx(k / n, abs=1e-15)
        assert s["threshold"] == threshold and s["confidence"] == 0.95
        ci = binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
        assert s["ci"] == pytest.approx([ci.low, ci.high], abs=1e-12)
        assert s["ci"][0] <= k / n <= s["ci"][1]
    return collisions


def test_summary_collision_rates_match_the_trial_table(reference):
    ref, summary = reference
    _check_summary_against_csv(ref)
    assert summary == json.loads((ref / "summary.json").read_text())
    # The threshold is GT's own minimum: no GT trial collides.
    assert all(summary[g]["GT"]["collisions"] == 0 for g in summary)


def test_summary_with_collisions_matches_the_trial_table(reference, tmp_path):
    # Two B-MAP trials pushed below the threshold (chunk files edited, checksums
    # updated): the merged table and summary must count them.
    out = _copy(reference, tmp_path)
    rows = read_trials_csv(out / "trials.csv")
    threshold = min(r["min_distance"] for r in rows if r["planner"] == "GT")
    info = json.loads((out / "study.json").read_text())
    for index, entry in info["chunks"].items():
        path = out / entry["file"]
        chunk = read_trials_csv(path)
        for r in chunk:
            if r["planner"] == "B-MAP" and r["trial"] in (0, 2):
                r["min_distance"] = 0.5 * threshold
        write_trials_csv(path, chunk)
        info["chunks"][index]["sha256"] = _sha256(path)
    (out / "study.json").write_text(json.dumps(info))
    summary = finish_study(out).summary
    assert _check_summary_against_csv(out) == 2
    assert sum(summary[g]["B-MAP"]["collisions"] for g in summary) == 2


def test_default_threshold_is_the_scenarios_reference_and_summary_names_it(reference, tmp_path):
    from inverse_games.scenarios import Intersection
    from inverse_games.scenarios._intersection import REFERENCE_THRESHOLD

    config = StudyConfig(**{**BASE, "threshold": "reference"})
    resolved, words = _study._resolve_threshold(Intersection(), config, None)
    assert resolved.collision_threshold == REFERENCE_THRESHOLD and "6950" in words
    # Another geometry has no stored threshold: the study's own GT runs decide.
    other, none = _study._resolve_threshold(Intersection(vehicle_radius=0.1), config, None)
    assert other.collision_threshold == 0.0 and none is None
    given, source = _study._resolve_threshold(Intersection(), CONFIG, "my screening")
    assert given.collision_threshold == 0.0 and source is None  # "from-gt" asked for
    # A study folder with the resolved setting: its rows are counted with the reference
    # threshold, and summary.json and table.md say where it comes from.
    out = _copy(reference, tmp_path)
    info = json.loads((out / "study.json").read_text())
    settings = info["settings"]["config"]
    settings.update(threshold="reference", collision_threshold=REFERENCE_THRESHOLD)
    info["threshold_source"] = words
    (out / "study.json").write_text(json.dumps(info))
    result = finish_study(out)
    assert result.threshold == REFERENCE_THRESHOLD and result.threshold_source == words
    summary = result.summary
    stats = [s for per in summary.values() for s in per.values()]
    assert all(s["threshold"] == REFERENCE_THRESHOLD for s in stats)
    assert all(s["threshold_source"] == words for s in stats)
    assert words in (out / "table.md").read_text()
    rows = read_trials_csv(out / "trials.csv")
    assert all(r["collision"] == (r["min_distance"] < REFERENCE_THRESHOLD) for r in rows)
    # The study's own rule names its trials.
    own = json.loads((reference[0] / "summary.json").read_text())
    assert "this study's 3 trials" in next(iter(own.values()))["GT"]["threshold_source"]
    # ... and says, with a warning, that so few GT trials make a noisy threshold.
    assert "fewer than 100" in next(iter(own.values()))["GT"]["threshold_source"]
    with pytest.warns(UserWarning, match="collision threshold .*fewer than 100"):
        again = finish_study(_copy(reference, tmp_path / "again"))
    group = again.groups[0]
    assert again.rate(group, "GT") == 0.0
    assert again.table() == (again.folder / "table.md").read_text()
    with pytest.raises(KeyError, match="no planner 'X'"):
        again.stats(group, "X")
    with pytest.raises(ConfigError, match="threshold: 'reference' or 'from-gt'"):
        StudyConfig(threshold="own")


def test_chunks_run_gt_first_and_alternate_the_other_planners():
    names = ("GT", "B-PinE", "B-MAP", "R-MLE")
    assert _chunk._planner_order(names, 0) == names
    assert _chunk._planner_order(names, 3) == ("GT", "R-MLE", "B-MAP", "B-PinE")
    assert _chunk._planner_order(("GT",), 1) == ("GT",)


# ---- one group, and planner names -----------------------------------------------------------
def test_group_study_screens_until_enough_and_runs_those_trials(run, tmp_path, monkeypatch):
    """Screening runs GT chunk by chunk until the group has `target` trials, the study
    then runs exactly those trials (their own ids, the same randomisation), with the
    threshold of all screened trials; a second call computes nothing."""
    import inverse_games.evaluation._group as _group
    from inverse_games.evaluation import run_group_study

    config = StudyConfig(**{**BASE, "trials": 1})
    summary = run_group_study(
        run, tmp_path / "g", config, group="S3", target=2, progress=False
    ).summary
    screen = json.loads((tmp_path / "g" / "screen.json").read_text())
    rows = [
        r for f in sorted((tmp_path / "g" / "screen").glob("*.csv")) for r in read_trials_csv(f)
    ]
    s3 = [r["trial"] for r in rows if r["group"] == "S3"][:2]
    group = json.loads((tmp_path / "g" / "group.json").read_text())
    assert len(s3) == 2 and group["trial_ids"] == s3 and screen["found"]["screened"] == len(rows)
    assert group["threshold"] == min(r["min_distance"] for r in rows)
    study = read_trials_csv(tmp_path / "g" / "study" / "trials.csv")
    assert sorted({r["trial"] for r in study}) == sorted(s3)
    # The study's GT rows are the screening's (same trials, same randomisation).
    gt = {r["trial"]: r["min_distance"] for r in study if r["planner"] == "GT"}
    assert all(
        math.isclose(gt[r["trial"]], r["min_distance"], rel_tol=1e-9)
        for r in rows
        if r["trial"] in gt
    )
    assert summary["S3"]["GT"]["threshold"] == group["threshold"]
    # Resumed: nothing is simulated again.
    monkeypatch.setattr(_group, "run_chunk", ChunkSpy(forbid=True))
    _spy(monkeypatch, forbid=True)
    again = run_group_study(
        run, tmp_path / "g", config, group="S3", target=2, progress=False
    ).summary
    assert again == summary


def test_planner_names_and_b_pine_variants():
    from inverse_games.evaluation import parse_planner
    from inverse_games.evaluation._planners import bpine_settings

    assert parse_planner("B-PinE+paper+medoid") == ("B-PinE", ("paper", "medoid"))
    assert parse_planner("B-PinE-exact") == ("B-PinE-exact", ())
    config = StudyConfig(branching_time="divergence", hedge_memory=0.9)
    assert bpine_settings(config, ()) == {
        "branching_time": "divergence",
        "hedge_memory": 0.9,
        "risk_aversion": 0.0,
        "merge_distance": 0.1,
        "representative": "mean",
        "equilibria": "observed",
        "camera": False,
    }
    # Options apply left to right over the study's settings.
    assert bpine_settings(config, ("paper", "medoid")) == {
        "branching_time": "horizon",
        "hedge_memory": 0.0,
        "risk_aversion": 0.0,
        "merge_distance": 0.0,
        "representative": "medoid",
        "equilibria": "tracked",
        "camera": False,
    }
    assert bpine_settings(config, ("nomerge",))["merge_distance"] == 0.0
    assert bpine_settings(config, ("tracked",))["equilibria"] == "tracked"
    assert bpine_settings(config, ("observed", "paper"))["equilibria"] == "tracked"
    assert bpine_settings(config, ("risk",))["risk_aversion"] > 0
    assert bpine_settings(config, ("camera",))["camera"] is True
    for name, words in [
        ("B-PinE+fast", "unknown option"),
        ("B-MAP+medoid", "only B-PinE takes"),
        ("Oracle", "unknown planner 'Oracle'"),
    ]:
        with pytest.raises(ConfigError, match=words):
            parse_planner(name)
    from inverse_games.evaluation._planners import make_planner
    from inverse_games.scenarios import Intersection

    with pytest.raises(
        ConfigError,
        match=r"'B-PinE\+camera': CameraPerception.from_model: the model has no image path",
    ):
        make_planner("B-PinE+camera", Intersection(), object(), StudyConfig())
    with pytest.raises(ConfigError, match="the exact belief reads no frames"):
        make_planner("B-PinE-exact+camera", Intersection(), object(), StudyConfig())
    with pytest.raises(ConfigError, match="trial_ids names 2 trials"):
        StudyConfig(trials=3, trial_ids=(4, 7))
    with pytest.raises(ConfigError, match="repeated trials"):
        StudyConfig(trials=2, trial_ids=(4, 4))
    assert StudyConfig(trials=2, trial_ids=(4, 7)).ids == (4, 7)


def test_studies_refuse_single_precision(run, tmp_path):
    """In float32 the same seed draws other trials: a study or a screening is refused,
    before any file is written, rather than silently playing other trials."""
    from inverse_games.evaluation import screen_trials

    jax.config.update("jax_enable_x64", False)
    try:
        with pytest.raises(StudyError, match="studies run in float64"):
            run_study(run, tmp_path / "s", CONFIG, progress=False)
        with pytest.raises(StudyError, match="studies run in float64"):
            screen_trials(run.scenario, tmp_path / "g", target=1, progress=False)
    finally:
        jax.config.update("jax_enable_x64", True)
    assert not any(tmp_path.iterdir())
