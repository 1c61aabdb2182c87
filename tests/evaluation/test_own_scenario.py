"""A user's own scenario runs through the planning study: the README's `Line` scenario
(taken from the README, `_readme_line`), trained with the README's quick settings, goes
through `inverse-games evaluate` with GT and B-MAP on 2 trials. Nothing in the study
knows the scenario: its hooks (`AbstractScenario.agent_positions`, `ego_steering`,
`trial_groups`) have plain defaults, checked here against values computed by hand."""

import csv
import json

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from _readme_line import readme_line  # noqa: E402

from inverse_games.cli import main  # noqa: E402
from inverse_games.data import generate_dataset  # noqa: E402
from inverse_games.evaluation import adapter_for, trial_inputs  # noqa: E402
from inverse_games.inference import TrainConfig, VAEConfig, train  # noqa: E402
from inverse_games.simulation import simulate  # noqa: E402


@pytest.fixture(scope="module")
def line_run(tmp_path_factory):
    """The README's run of `Line`: 20 episodes, one ELBO epoch."""
    root = tmp_path_factory.mktemp("line")
    generate_dataset(readme_line()(), root / "data", episodes=20, seed=1, progress=False)
    model = VAEConfig(latent_dim=2, encoder_widths=(32,), decoder_widths=(32,))
    quick = TrainConfig(method="elbo", epochs=1, batch_size=16, learning_rate=1e-2)
    train(root / "data", root / "run", model_config=model, train_config=quick, progress=False)
    return root / "run"


def test_default_hooks_of_a_users_scenario():
    line = readme_line()()
    states = np.arange(2 * 3 * 4, dtype=float).reshape(2, 3, 4)  # (E, S + 1, nx)
    ego, opponent = line.agent_positions(states)
    # Each player's (p, v) block: the position is its first half.
    np.testing.assert_array_equal(ego, states[..., 0:1])
    np.testing.assert_array_equal(opponent, states[..., 2:3])
    controls = np.array([[[3.0, 5.0], [-4.0, 1.0]]])  # (E, S, nu): the ego's first
    np.testing.assert_array_equal(line.ego_steering(controls), [[3.0, 4.0]])
    batch = type("Batch", (), {"states": states})()
    assert list(line.trial_groups(batch)) == ["all", "all"]
    assert adapter_for(line).groups(batch).tolist() == ["all", "all"]
    assert line.view == "plain"


def test_readme_line_runs_through_evaluate(line_run, tmp_path, capsys):
    out = tmp_path / "study"
    argv = ["evaluate", "--run", str(line_run), "--trials", "2", "--planners", "GT,B-MAP"]
    code = main([*argv, "--workers", "1", "--quiet", "--out", str(out)])
    assert code == 0, capsys.readouterr().err
    with open(out / "trials.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert sorted((r["planner"], int(r["trial"])) for r in rows) == [
        ("B-MAP", 0),
        ("B-MAP", 1),
        ("GT", 0),
        ("GT", 1),
    ]
    assert {r["group"] for r in rows} == {"all"}
    # GT's closest approach, by hand: the trials' GT episodes, |p_ego - p_opponent|.
    line = readme_line()()
    x0, params = trial_inputs(line, 0, 0, 2)
    gt = np.asarray(simulate(line, x0, params, steps=line.episode_steps).states)
    expected = np.abs(gt[..., 0] - gt[..., 2]).min(axis=1)
    got = [float(r["min_distance"]) for r in rows if r["planner"] == "GT"]
    np.testing.assert_allclose(sorted(got), sorted(expected), rtol=1e-9)
    for r in rows:
        assert np.isfinite(float(r["ego_cost"])) and np.isfinite(float(r["steering"]))
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary) == {"all"} and set(summary["all"]) == {"GT", "B-MAP"}
    assert summary["all"]["GT"]["trials"] == 2
    assert (out / "figures" / "study_all.png").is_file()
