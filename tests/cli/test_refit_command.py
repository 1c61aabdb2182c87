"""`inverse-games refit` on a copy of the toy-line run: the refitted model is the run's
model afterwards, rounds resume and continue, other settings are refused, and the
refitted prior sits on the data's two goal modes (-0.5 and 0.5, the toy's truth)."""

import json
import shutil

import numpy as np

from inverse_games.cli import main
from inverse_games.inference import load_run


def test_refit_writes_resumes_and_finds_the_modes(toy_run, toy_dataset, tmp_path, capsys):
    run = tmp_path / "run"
    shutil.copytree(toy_run, run)
    before = load_run(run)
    base = ["refit", "--run", str(run), "--data", str(toy_dataset), "--quiet"]
    args = [*base, "--steps", "400"]
    assert main([*args, "--rounds", "1"]) == 0
    assert "1 refit rounds" in capsys.readouterr().out
    info = json.loads((run / "run.json").read_text())
    assert info["model"]["file"] == "refit/model-001.eqx" and (run / "prior.png").is_file()
    assert info["model"]["epoch"] == before.best_epoch
    assert info["refit"]["base"]["file"] == before.info["model"]["file"]

    # More rounds continue from the last; the same number again does nothing.
    assert main([*args, "--rounds", "2"]) == 0
    info = json.loads((run / "run.json").read_text())
    assert [r["round"] for r in info["refit"]["rounds"]] == [1, 2]
    assert main([*args, "--rounds", "2"]) == 0
    assert json.loads((run / "run.json").read_text()) == info
    capsys.readouterr()

    # Other settings on a refitted run are refused, naming the problem.
    assert main([*base, "--steps", "100", "--rounds", "3"]) == 2
    assert "refitted with other settings" in capsys.readouterr().err

    # The refitted prior: two components at the toy's goal modes, weighted about evenly.
    after = load_run(run)
    modes = np.sort(np.asarray(after.model.sample_prior(4000, key=_key(0)))[:, 0])
    low, high = modes[modes < 0], modes[modes > 0]
    assert abs(low.mean() + 0.5) < 0.1 and abs(high.mean() - 0.5) < 0.1, (low.mean(), high.mean())
    assert 0.35 < len(low) / len(modes) < 0.65
    assert low.std() < 0.3 and high.std() < 0.3


def _key(i):
    import jax

    return jax.random.PRNGKey(i)
