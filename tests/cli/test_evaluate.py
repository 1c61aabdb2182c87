"""`inverse-games evaluate`: argument and input errors are one clear line (no study is
simulated here; tests/evaluation/test_study.py runs small studies)."""

import pytest

from inverse_games.cli import main


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--run", "/no/such/run"], "/no/such/run"),
        (["--run", "pretrained:nope"], "no pretrained run 'nope'"),
        (["--run", "pretrained:intersection", "--trials", "0"], "--trials: must be"),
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


# `evaluate` takes a run of any scenario: tests/evaluation/test_own_scenario.py runs the
# README's `Line` through it.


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


def test_evaluate_help_lists_every_b_pine_option(capsys):
    from inverse_games.evaluation._planners import OPTIONS

    with pytest.raises(SystemExit):
        main(["evaluate", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    listed = text.split("(options:")[1].split(")")[0]
    assert sorted(o.strip() for o in listed.split(",")) == sorted(OPTIONS)


def test_evaluate_threshold_option():
    from inverse_games.cli._evaluate import _threshold

    assert _threshold("from-gt") == {"threshold": "from-gt", "collision_threshold": 0.0}
    assert _threshold("reference") == {"threshold": "reference", "collision_threshold": 0.0}
    assert _threshold("0.09") == {"collision_threshold": 0.09}
    for bad in ("-1", "nan", "own", "0"):
        with pytest.raises(ValueError, match="--threshold must be 'reference', 'from-gt' or a"):
            _threshold(bad)
