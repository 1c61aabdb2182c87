"""`inverse-games demo` end to end: writes its picture and summary, rejects bad options."""

import json

from inverse_games.cli import main


def test_demo_writes_png_and_summary(tmp_path, capsys):
    out = tmp_path / "demo"
    # The planning part is tested on its own below (short episodes).
    assert (
        main(["demo", "--out", str(out), "--episodes", "2", "--study-trials", "0", "--no-camera"])
        == 0
    )
    png = out / "intersection_equilibria.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    summary = json.loads((out / "summary.json").read_text())
    assert len(summary["solves"]) == 4
    assert all(s["converged"] and s["residual"] <= 1e-8 for s in summary["solves"])
    # The dataset part: a loadable dataset, an animation and pictures of it.
    from inverse_games.data import load_dataset

    assert load_dataset(out / "dataset").n_episodes == 2
    assert (out / "episode.gif").read_bytes()[:6] in (b"GIF89a", b"GIF87a")
    for name in ("episode.png", "dataset_goals.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # Nothing half-written is left behind.
    assert sorted(p.name for p in out.iterdir()) == [
        "dataset",
        "dataset_goals.png",
        "episode.gif",
        "episode.png",
        "intersection_equilibria.png",
        "learned_prior.png",
        "posterior.png",
        "summary.json",
    ]
    printed = capsys.readouterr().out
    assert "converged=True" in printed
    # The belief part: the pretrained VAE's posterior (no solve), the training part
    # skipped on two episodes (fewer windows than a batch).
    assert "1000 posterior samples in" in printed and "training skipped" in printed
    # Every stage is announced, and the failed solves counted are explained where shown.
    assert "simulating 2 receding-horizon episodes" in printed and "compiling" in printed
    assert "failed solves" in printed and "a failed solve is a step where" in printed


def test_demo_rejects_an_ego_start_off_the_lane(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path), "--ego-y", "5.0"]) == 2
    assert "--ego-y" in capsys.readouterr().err


def test_demo_planning_part_writes_its_table_and_picture(tmp_path, capsys):
    from inverse_games.cli._demo_planning import planning_part

    # Two of the six planners: every planner's episode is tested in tests/planning, and
    # the MLE planners' compilation would double this test's time.
    planning_part(tmp_path, trials=2, steps=20, planners=("B-PinE", "B-MAP"))
    table = (tmp_path / "study" / "table.md").read_text()
    for name in ("GT", "B-PinE", "B-MAP"):
        assert f"| {name} " in table or f" {name} |" in table
    png = tmp_path / "bpine_episode.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    assert "wrote" in capsys.readouterr().out


def test_demo_camera_part_reads_the_intent_from_the_first_frame(tmp_path, capsys):
    from inverse_games.cli._demo_camera import camera_part

    figures = camera_part(tmp_path, opponents=4)
    # New opponents (not the model's episodes), at their first step: the frame alone puts
    # the posterior on the intent the colour stands for.
    rows = figures["opponents"]
    assert {r["colour"] for r in rows} == {"blue", "red"}
    assert all((r["colour"] == "blue") == (r["intent"] == "left turn") for r in rows)
    assert all(r["frame_only_mass"] > 0.95 for r in rows), rows
    png = tmp_path / "camera_posterior.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    assert "from the frame alone" in capsys.readouterr().out
