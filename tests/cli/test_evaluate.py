"""`inverse-games evaluate`: argument and input errors are one clear line (no study is
simulated here; tests/evaluation/test_study.py runs small studies)."""

import pytest

from inverse_games.cli import main


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--run", "/no/such/run"], "/no/such/run"),
        (["--run", "pretrained:nope"], "no pretrained run 'nope'"),
        (["--run", "pretrained:intersection", "--trials", "0"], "[study] trials"),
        (
            ["--run", "pretrained:intersection", "--planners", "GT,Oracle"],
            "unknown planner 'Oracle'",
        ),
        (["--run", "pretrained:intersection", "--workers", "0"], "--workers must be >= 1"),
        (
            ["--run", "pretrained:intersection", "--config", "/no/such.toml"],
            "no such configuration",
        ),
    ],
)
def test_evaluate_errors_name_the_problem(argv, message, capsys, tmp_path):
    code = main(["evaluate", "--out", str(tmp_path / "study"), "--quiet", *argv])
    err = capsys.readouterr().err
    assert code == 2
    assert message in err
    assert len(err.strip().splitlines()) == 1


def test_evaluate_refuses_a_run_of_another_scenario(toy_run, tmp_path, capsys):
    code = main(["evaluate", "--run", str(toy_run), "--out", str(tmp_path / "s"), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2
    assert "'toy-line' run" in err and "intersection" in err


def test_evaluate_config_typo_suggests_the_key(tmp_path, capsys):
    config = tmp_path / "study.toml"
    config.write_text("[study]\ntrails = 10\n")
    code = main(
        [
            "evaluate",
            "--run",
            "pretrained:intersection",
            "--config",
            str(config),
            "--quiet",
            "--out",
            str(tmp_path / "s"),
        ]
    )
    err = capsys.readouterr().err
    assert code == 2 and "did you mean 'trials'" in err
