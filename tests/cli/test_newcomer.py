"""What a new user meets first: `pretrained:NAME` wherever a run is taken, a misspelt
flag answered with the right one, errors that name the flag or the file, and inputs
that cannot work refused before any work (no training, no shard written)."""

import json
import time

import pytest

from inverse_games.cli import main
from inverse_games.cli._main import _parser
from inverse_games.cli._runs import open_run, writable_run
from inverse_games.data import DatasetError, FrameConfig, generate_dataset
from inverse_games.inference import load_run
from inverse_games.scenarios import Highway, Intersection


@pytest.fixture(scope="module")
def intersection_data(tmp_path_factory):
    """One short intersection episode: windows of the pretrained model's horizon."""
    scenario = Intersection()
    out = tmp_path_factory.mktemp("intersection") / "data"
    steps = scenario.horizon + 3  # window starts 0..3
    generate_dataset(scenario, out, episodes=1, steps=steps, seed=0, progress=False)
    return out


def test_posterior_reads_a_pretrained_run(intersection_data, tmp_path, monkeypatch, capsys):
    # The README offers `pretrained:intersection` on the command line; the figures go to
    # the working folder (the pretrained run's folder is part of the installed package).
    monkeypatch.chdir(tmp_path)
    argv = ["posterior", "--run", "pretrained:intersection", "--data", str(intersection_data)]
    assert main([*argv, "--episode", "0", "--steps", "0,3", "--samples", "50"]) == 0
    for name in ("posterior-episode-0.png", "posterior-episode-0-prior.png"):
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "training episode 0" in capsys.readouterr().out
    assert main(["posterior", "--run", "pretrained:nope", "--data", str(intersection_data)]) == 2
    assert "no pretrained run 'nope'" in capsys.readouterr().err


def test_every_run_argument_is_opened_the_same_way(toy_run):
    # A folder and a pretrained name give the same TrainedRun as the library's own calls.
    assert open_run(str(toy_run)).folder == load_run(toy_run).folder
    assert open_run("pretrained:intersection").scenario.name == "intersection"


def test_refit_works_on_a_copy_of_a_pretrained_run(toy_run, toy_dataset, tmp_path, capsys):
    # In place, a pretrained run would be rewritten inside the package: refused, saying how.
    code = main(["refit", "--run", "pretrained:intersection", "--data", str(tmp_path)])
    assert code == 2 and "add --out FOLDER" in capsys.readouterr().err
    # A run that refit refuses (trained by episodes) is refused before it is copied.
    argv = ["refit", "--run", "pretrained:intersection", "--data", str(tmp_path)]
    assert main([*argv, "--out", str(tmp_path / "episodes-copy")]) == 2
    assert "trained by episodes" in capsys.readouterr().err
    assert not (tmp_path / "episodes-copy").exists()
    # With --out the run is copied there once; a second call finds the copy.
    copy = writable_run("pretrained:intersection", str(tmp_path / "copy"))
    source = open_run("pretrained:intersection")
    assert json.loads((copy / "run.json").read_text()) == source.info
    assert load_run(copy).best_epoch == source.best_epoch
    (copy / "marker").write_text("kept")
    assert writable_run("pretrained:intersection", str(copy)) == copy
    assert (copy / "marker").is_file()
    # The command refits the copy and leaves the run it was given as it was.
    before = open_run(str(toy_run)).info
    copy_of_toy = tmp_path / "toy-copy"
    argv = ["refit", "--run", str(toy_run), "--out", str(copy_of_toy), "--data", str(toy_dataset)]
    assert main([*argv, "--rounds", "1", "--steps", "50", "--quiet"]) == 0
    assert f"{copy_of_toy}: 1 refit rounds" in capsys.readouterr().out
    assert "refit" in json.loads((copy_of_toy / "run.json").read_text())
    assert json.loads((toy_run / "run.json").read_text()) == before
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("")
    with pytest.raises(ValueError, match="holds no run"):
        writable_run("pretrained:intersection", str(tmp_path / "full"))


def test_a_misspelt_flag_gets_the_right_one(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["generate", "--episods", "40", "--out", str(tmp_path / "d")])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert "unrecognized argument --episods; did you mean --episodes?" in err
    assert "usage: inverse-games generate" in err  # the command's usage, not the top level's
    # Even where a required flag is missing (often the misspelt one), and with `=VALUE`.
    with pytest.raises(SystemExit):
        main(["train", "--dta=x"])
    assert "unrecognized argument --dta; did you mean --data?" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["evaluate", "--run", "pretrained:intersection", "--zzzz"])
    assert "--zzzz (see inverse-games evaluate --help)" in capsys.readouterr().err
    assert not (tmp_path / "d").exists()
    # argparse's abbreviations stay: an unambiguous prefix is its flag.
    args = _parser().parse_args(["generate", "--epis", "3", "--out", "d"])
    assert args.episodes == 3


def test_value_errors_name_the_flag_and_the_file(toy_dataset, tmp_path, capsys):
    base = ["evaluate", "--run", "pretrained:intersection", "--out", str(tmp_path / "s")]
    assert main([*base, "--trials", "0", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "--trials: must be a positive integer, got 0" in err and "[study]" not in err
    bad = tmp_path / "bad.toml"
    bad.write_text('[train]\nepochs = "3"\n')
    code = main(["train", "--data", str(toy_dataset), "--out", str(tmp_path / "r")] + [
        "--config", str(bad)
    ])  # fmt: skip
    err = capsys.readouterr().err
    assert code == 2 and f"{bad}: [train] epochs: must be an integer" in err
    study = tmp_path / "study.toml"
    study.write_text('[study]\nchunk = "3"\n')
    assert main([*base, "--config", str(study), "--quiet"]) == 2
    assert f"{study}: [study] chunk: must be an integer" in capsys.readouterr().err


def test_image_modality_without_frames_fails_before_training(toy_dataset, tmp_path, capsys):
    out = tmp_path / "run"
    t0 = time.perf_counter()
    argv = ["train", "--data", str(toy_dataset), "--out", str(out), "--quiet"]
    assert main([*argv, "--modalities", "image,trajectory"]) == 2
    err = capsys.readouterr().err
    assert "has no frames" in err and len(err.strip().splitlines()) == 1
    assert not out.exists()  # nothing trained, nothing written
    assert time.perf_counter() - t0 < 30  # a training of the toy takes longer


def test_highway_frames_are_refused_before_any_work(tmp_path, capsys):
    out = tmp_path / "highway"
    argv = ["generate", "--scenario", "highway", "--frames", "--episodes", "2", "--quiet"]
    assert main([*argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert "no renderer for the 'highway' scenario" in err and len(err.splitlines()) == 1
    assert not out.exists()  # no shard, no manifest
    # The library refuses it as early.
    with pytest.raises(DatasetError, match="no renderer"):
        generate_dataset(Highway(), out, episodes=2, frames=FrameConfig(), progress=False)
    assert not out.exists()
