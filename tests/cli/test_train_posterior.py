"""`inverse-games train` and `inverse-games posterior` on the toy-line dataset."""

import json

import pytest
from conftest import FAST, SMALL

from inverse_games.cli import main
from inverse_games.inference import load_run
from inverse_games.inference.belief._config_io import config_to_dict


def _toml(data: dict) -> str:
    lines = []
    for table, entries in data.items():
        lines.append(f"[{table}]")
        for k, v in entries.items():
            if v is None:
                continue
            lines.append(f"{k} = {json.dumps(v)}")
    return "\n".join(lines) + "\n"


def test_train_then_posterior(toy_dataset, tmp_path, capsys):
    config = tmp_path / "toy.toml"
    cfg = config_to_dict(SMALL, FAST)
    cfg["train"]["epochs"] = 1
    cfg["train"]["keep_models"] = False
    config.write_text(_toml(cfg))
    out = tmp_path / "run"
    code = main(
        ["train", "--data", str(toy_dataset), "--out", str(out), "--config", str(config), "--quiet"]
    )
    assert code == 0
    assert (out / "learning_curve.png").is_file() and (out / "prior.png").is_file()
    assert "1 epochs, validation -ELBO" in capsys.readouterr().out
    # Raising --epochs resumes the same run for one more epoch.
    assert (
        main(["train", "--data", str(toy_dataset), "--out", str(out), "--epochs", "2", "--quiet"])
        == 0
    )
    assert "resuming" in capsys.readouterr().out
    assert [h["epoch"] for h in load_run(out).history] == [1, 2]
    png = tmp_path / "post.png"
    code = main(
        [
            "posterior",
            "--run",
            str(out),
            "--data",
            str(toy_dataset),
            "--steps",
            "0,3",
            "--out",
            str(png),
        ]
    )
    assert code == 0 and png.is_file() and (tmp_path / "post-prior.png").is_file()
    assert "validation episode" in capsys.readouterr().out


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--steps", "0,x"], "--steps must be comma-separated integers"),
        (["--steps", "0,99"], "--steps [99]: episode"),
        (["--episode", "999"], "--episode 999"),
        (["--samples", "0"], "--samples must be >= 1"),
    ],
)
def test_posterior_errors_name_the_argument(toy_run, toy_dataset, argv, message, capsys):
    code = main(["posterior", "--run", str(toy_run), "--data", str(toy_dataset), *argv])
    assert code == 2
    assert message in capsys.readouterr().err


def test_train_errors_are_one_line(toy_dataset, tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[train]\nepoch = 3\n")
    code = main(
        ["train", "--data", str(toy_dataset), "--out", str(tmp_path / "r"), "--config", str(bad)]
    )
    assert code == 2
    err = capsys.readouterr().err
    assert "unknown key 'epoch'; did you mean 'epochs'?" in err and "Traceback" not in err
    for modalities, words in [
        ("image", "'trajectory' or 'image,trajectory', got 'image'"),
        ("trajectory,lidar", "(unknown: lidar)"),
    ]:
        argv = ["--data", str(toy_dataset), "--out", str(tmp_path / "r"), "--modalities"]
        assert main(["train", *argv, modalities]) == 2
        assert words in capsys.readouterr().err
    argv = ["--data", str(toy_dataset), "--out", str(tmp_path / "r"), "--expert", "cnn"]
    assert main(["train", *argv]) == 2
    assert "--expert are settings of --modalities image" in capsys.readouterr().err
    code = main(["train", "--data", str(tmp_path / "none"), "--out", str(tmp_path / "r")])
    assert code == 2 and "no such dataset folder" in capsys.readouterr().err
    code = main(["posterior", "--run", str(tmp_path / "none"), "--data", str(toy_dataset)])
    assert code == 2 and "no such run folder" in capsys.readouterr().err
