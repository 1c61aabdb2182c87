"""The demo is never silent for long: every stage is announced (flushed) before its work
starts, the training is the default method's, and the study has a progress bar. The
heavy calls are replaced by stand-ins that record what they were given and what had been
printed by then (the whole demo runs in tests/cli/test_demo.py)."""

import io

import pytest

from inverse_games.cli._stages import FAILED_SOLVES, announce


class _Stream(io.StringIO):
    def __init__(self):
        super().__init__()
        self.flushed_at = []

    def flush(self):
        self.flushed_at.append(len(self.getvalue()))
        super().flush()


def test_a_stage_line_is_flushed_and_says_when_it_compiles():
    stream = _Stream()
    line = announce("simulating 8 episodes", compiling="the solver", seconds=30, stream=stream)
    assert line == (
        "  simulating 8 episodes (compiling the solver first: about 30 s on 2 cores on a "
        "first run) ..."
    )
    assert stream.getvalue() == line + "\n"
    assert stream.flushed_at == [len(line) + 1]  # shown at once, even through a pipe
    assert announce("drawing", stream=stream) == "  drawing ..."
    assert announce("a", compiling="b", stream=stream) == "  a (compiling b first) ..."
    # The explanation of a failed solve says what it is and what the car does then.
    assert "tolerance" in FAILED_SOLVES and "previous plan" in FAILED_SOLVES


class _Stop(Exception):
    pass


def test_the_demo_trains_by_the_default_method(toy_dataset, tmp_path, monkeypatch, capsys):
    import inverse_games.inference as inference
    from inverse_games.cli._demo import _training_part

    seen = {}

    def fake_train(data, folder, *, train_config, **kw):
        seen["config"] = train_config
        seen["printed"] = capsys.readouterr().out
        raise _Stop

    monkeypatch.setattr(inference, "train", fake_train)
    (tmp_path / "dataset").symlink_to(toy_dataset)
    with pytest.raises(_Stop):
        _training_part(tmp_path, 1)
    assert seen["config"].method == inference.TrainConfig().method == "episodes"
    # Demo sizes: far fewer simulated episodes and encoder steps than the defaults.
    assert seen["config"].simulated_episodes < inference.TrainConfig().simulated_episodes
    assert seen["config"].encoder_steps < inference.TrainConfig().encoder_steps
    assert "training a fresh structured VAE by the default method" in seen["printed"]
    assert "compiling" in seen["printed"]


def test_the_demo_study_has_a_bar_and_is_announced(tmp_path, monkeypatch, capsys):
    import inverse_games.evaluation as evaluation
    from inverse_games.cli._demo_planning import planning_part

    seen = {}

    def fake_run_study(run, folder, config, **kw):
        seen["kw"] = kw
        seen["printed"] = capsys.readouterr().out
        raise _Stop

    monkeypatch.setattr(evaluation, "run_study", fake_run_study)
    with pytest.raises(_Stop):
        planning_part(tmp_path, trials=2, steps=10)
    assert seen["kw"].get("progress") is True  # a bar like `evaluate`'s
    printed = seen["printed"]
    assert "planning study: 2 trials" in printed
    assert "each planner compiles its solver on its first step" in printed
