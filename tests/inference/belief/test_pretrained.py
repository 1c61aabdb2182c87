"""The runs shipped with the package: named by their folders, all in the current run
format, and a run of an earlier format refused with a message saying what to do."""

import json
import shutil

import jax
import pytest

from inverse_games.inference import (
    MultiModalVAE,
    RunError,
    StructuredVAE,
    VAEConfig,
    load_run,
    pretrained,
)
from inverse_games.inference.belief._checkpoint import VERSION
from inverse_games.inference.belief._run import PRETRAINED

jax.config.update("jax_enable_x64", True)


@pytest.mark.parametrize("name", PRETRAINED)
def test_every_shipped_run_is_named_by_its_folder_and_current(name):
    run = pretrained(name)
    assert run.folder.name == name and run.info["version"] == VERSION
    assert isinstance(run.model, MultiModalVAE if name.endswith("colour") else StructuredVAE)


def test_the_default_is_the_episodes_model_and_the_elbo_one_is_the_papers():
    assert pretrained().folder.name == "intersection"
    assert pretrained().train_config.method == "episodes"
    elbo = pretrained("intersection-elbo")
    assert elbo.train_config.method == "elbo"
    assert elbo.model_config == VAEConfig.preset("authors", latent_dim=16)
    assert elbo.best_epoch == 18


def test_unknown_names_list_the_shipped_ones():
    with pytest.raises(ValueError, match="intersection-episodes.*available.*intersection-elbo"):
        pretrained("intersection-episodes")


def test_a_run_of_an_earlier_format_is_refused(tmp_path):
    folder = shutil.copytree(pretrained("intersection-elbo").folder, tmp_path / "old")
    info = json.loads((folder / "run.json").read_text())
    (folder / "run.json").write_text(json.dumps({**info, "version": 1}))
    with pytest.raises(RunError, match="run format version 1, this library reads"):
        load_run(folder)
