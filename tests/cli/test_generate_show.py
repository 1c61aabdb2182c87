"""`inverse-games generate` and `inverse-games show` end to end, on a tiny highway dataset
(the highway compiles quickly; `show --no-animation` does not re-simulate), the messages a
user meets, and Ctrl-C during a parallel generation (a real SIGINT to a subprocess)."""

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)

import pytest  # noqa: E402

import inverse_games.data._format as fmt  # noqa: E402
import inverse_games.data._generate as gen  # noqa: E402
import inverse_games.data._shards as shards  # noqa: E402
from inverse_games.cli import main  # noqa: E402
from inverse_games.data import generate_dataset, load_dataset  # noqa: E402
from inverse_games.scenarios import Highway, Intersection  # noqa: E402

PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("cli") / "highway"
    args = ["generate", "--scenario", "highway", "--episodes", "4", "--chunk", "2"]
    # One worker: compiled in this process, no spawned processes (the Ctrl-C test has them).
    assert main([*args, "--workers", "1", "--out", str(out), "--quiet"]) == 0
    return out


def test_generate_writes_a_loadable_dataset(dataset):
    data = load_dataset(dataset)
    s = data.summary()
    assert s["scenario"] == "highway" and s["episodes"] == 4 and s["shards"] == 2
    assert s["steps"] == data.scenario.episode_steps  # CLI default: full episodes
    assert sorted(p.name for p in dataset.iterdir()) == [
        "manifest.json",
        "shard-00000.npz",
        "shard-00001.npz",
    ]


def test_generate_rerun_resumes_and_other_settings_are_refused(dataset, capsys):
    base = ["generate", "--scenario", "highway", "--episodes", "4", "--chunk", "2"]
    assert main([*base, "--out", str(dataset), "--quiet"]) == 0  # complete: nothing to do
    out = capsys.readouterr().out
    assert "episodes=4" in out and "scenario=highway" in out  # the summary line
    assert main([*base, "--out", str(dataset), "--quiet", "--noise", "0.1"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"inverse-games generate: error: {dataset}: holds a dataset with other")
    assert "(observation_noise)" in err
    assert err.count("\n") == 1
    assert main([*base, "--out", str(dataset), "--quiet", "--val-fraction", "1.5"]) == 2
    err = capsys.readouterr().err
    assert err == "inverse-games generate: error: --val-fraction must lie in [0, 1), got 1.5\n"


def test_show_prints_the_summary_and_writes_the_plots(dataset, tmp_path, capsys):
    plots = tmp_path / "plots"
    assert main(["show", str(dataset), "--no-animation", "--plots", str(plots)]) == 0
    out = capsys.readouterr().out
    summary = load_dataset(dataset).summary()
    for key, value in summary.items():
        assert f"{key:18s} {value}" in out
    written = sorted(p.name for p in plots.iterdir())
    assert written == ["episode_0.png", "prior_samples.png"]  # no half-written files
    for name in written:
        assert (plots / name).read_bytes()[:8] == PNG
        assert f"wrote {plots / name}" in out


def test_show_default_plot_folder_and_episode_choice(dataset, tmp_path, capsys):
    folder = shutil.copytree(dataset, tmp_path / "copy")
    assert main(["show", str(folder), "--no-animation", "--episode", "3"]) == 0
    assert (folder / "plots" / "episode_3.png").read_bytes()[:8] == PNG
    capsys.readouterr()
    assert main(["show", str(folder), "--no-animation", "--episode", "4"]) == 2
    assert "--episode 4 out of range" in capsys.readouterr().err


def test_show_on_a_folder_that_is_not_a_dataset(tmp_path, capsys):
    assert main(["show", str(tmp_path), "--no-animation"]) == 2
    err = capsys.readouterr().err
    assert (
        err == f"inverse-games show: error: {tmp_path / 'manifest.json'}: missing manifest "
        "(not a dataset folder?)\n"
    )
    assert main(["show", str(tmp_path / "nope")]) == 2
    assert f"{tmp_path / 'nope'}: no such dataset folder" in capsys.readouterr().err


def _error_line(capsys) -> str:
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return err


@pytest.mark.parametrize(
    "args, message",
    [
        (["--episodes", "0"], "--episodes must be >= 1, got 0"),
        (["--episodes", "-3"], "--episodes must be >= 1, got -3"),
        (["--chunk", "0"], "--chunk must be >= 1, got 0"),
        (["--workers", "0"], "--workers must be >= 1, got 0"),
        (["--noise", "-1"], "--noise must be >= 0, got -1.0"),
        (["--frames", "--frame-size", "8"], "--frame-size must lie in 16..1024 pixels, got 8"),
        (["--frame-size", "64"], "--frame-size is a setting of --frames; add --frames"),
        (
            ["--scenario", "highway", "--cue", "colour"],
            "--cue is an option of the intersection, not of 'highway'",
        ),
    ],
)
def test_generate_bad_numbers_name_the_argument(tmp_path, capsys, args, message):
    out = tmp_path / "ds"
    assert main(["generate", "--out", str(out), "--quiet", *args]) == 2
    assert _error_line(capsys) == f"inverse-games generate: error: {message}\n"
    assert not out.exists()


def test_generate_out_naming_a_file(tmp_path, capsys):
    path = tmp_path / "notes.txt"
    path.write_text("mine")
    assert main(["generate", "--out", str(path), "--quiet"]) == 2
    assert _error_line(capsys) == (
        f"inverse-games generate: error: --out {path}: exists and is not a folder (name a new "
        "or a dataset folder)\n"
    )
    assert main(["generate", "--out", str(path / "sub"), "--quiet"]) == 2
    assert _error_line(capsys) == (
        f"inverse-games generate: error: --out {path / 'sub'}: {path} is not a folder\n"
    )
    assert path.read_text() == "mine"


def test_generate_help_shows_the_defaults(capsys):
    with pytest.raises(SystemExit) as info:
        main(["generate", "--help"])
    assert info.value.code == 0
    text = " ".join(capsys.readouterr().out.split())  # argparse wraps lines
    for default in (
        "what to simulate (default: intersection)",
        "number of episodes (default: 700)",
        "random seed (default: 0)",
        "(default: 0.2)",
        f"(default: the scenario's sensor_noise: intersection {Intersection().sensor_noise}, "
        f"highway {Highway().sensor_noise} m/s",
        f"each at most {gen.MAX_CHUNK} episodes and at most 1/{gen.MIN_CHUNKS} of the dataset",
        "700 episodes -> 4 x 175",
        "Ctrl-C loses at most the chunks in flight, one per worker",
        f"one per CPU on a CPU backend, here {os.cpu_count()}",
    ):
        assert default in text, default
    assert gen.default_chunk(700) == 175  # what the help says


def test_show_on_a_damaged_dataset_says_how_to_repair_it(dataset, tmp_path, capsys):
    folder = shutil.copytree(dataset, tmp_path / "damaged")
    shard = folder / "shard-00001.npz"
    shard.write_bytes(shard.read_bytes()[:-10])
    assert main(["show", str(folder), "--no-animation"]) == 2
    err = _error_line(capsys)
    assert err.startswith(f"inverse-games show: error: {shard}: checksum mismatch")
    assert "run the same `inverse-games generate` command" in err and "repair" in err


def test_show_animates_a_highway_episode(dataset, tmp_path, capsys):
    from PIL import Image

    plots = tmp_path / "plots"
    assert main(["show", str(dataset), "--episode", "1", "--plots", str(plots)]) == 0
    out = capsys.readouterr().out
    assert sorted(p.name for p in plots.iterdir()) == [
        "episode_1.gif",
        "episode_1.png",
        "prior_samples.png",
    ]
    assert f"wrote {plots / 'episode_1.gif'}" in out and "differs" not in out
    with Image.open(plots / "episode_1.gif") as gif:
        assert gif.format == "GIF"
        assert gif.n_frames == load_dataset(dataset).manifest["steps"] + 1  # every state


# ---- Ctrl-C ----------------------------------------------------------------------------------
def _group_is_gone(pgid: int, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            os.killpg(pgid, 0)
        except ProcessLookupError:
            return True
        time.sleep(0.05)
    return False


def test_ctrl_c_stops_a_parallel_generate_at_once_and_the_rerun_finishes_it(tmp_path, monkeypatch):
    """SIGINT to the whole process group, as a terminal sends it: the command stops within
    seconds, its workers are gone, every shard written so far is in the manifest, no
    temporary file is left, and the resume simulates only the chunks without a recorded
    shard and gives the files of an uninterrupted run, bit for bit."""
    episodes, out = 6, tmp_path / "interrupted"
    run_cli = "import sys; from inverse_games.cli import main; sys.exit(main())"
    cmd = [sys.executable, "-c", run_cli, "generate", "--scenario"]
    cmd += ["highway", "--episodes", str(episodes), "--chunk", "1", "--workers", "2"]
    proc = subprocess.Popen(
        [*cmd, "--out", str(out), "--quiet"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline and proc.poll() is None:
            try:
                if json.loads((out / "manifest.json").read_text())["shards"]:
                    break  # the first shard has landed
            except (FileNotFoundError, json.JSONDecodeError):
                pass
            time.sleep(0.05)
        assert proc.poll() is None, proc.communicate()
        os.killpg(proc.pid, signal.SIGINT)
        t0 = time.monotonic()
        _, err = proc.communicate(timeout=30)
        stopped = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert stopped < 5, stopped  # not the ~1 s per chunk of finishing the running ones
    assert proc.returncode == 130, err
    assert err == (
        "inverse-games generate: interrupted; the shards written so far are kept: run the "
        "same command again to resume\n"
    )
    assert _group_is_gone(proc.pid, timeout=5)  # workers terminated, none left running

    manifest = json.loads((out / "manifest.json").read_text())
    assert not manifest["complete"]
    recorded = {s["file"] for s in manifest["shards"]}
    assert 1 <= len(recorded) < episodes
    for entry in manifest["shards"]:
        assert fmt.sha256(out / entry["file"]) == entry["sha256"]
    names = {p.name for p in out.iterdir()}
    assert not [n for n in names if n.startswith(".")], names  # no temporary files
    assert all(re.fullmatch(r"shard-\d{5}\.npz", n) for n in names - {"manifest.json"})

    calls, real = [], shards.simulate_chunk

    def counting(scenario, settings, start, stop, progress=None):
        calls.append((start, stop))
        return real(scenario, settings, start, stop, progress=progress)

    monkeypatch.setattr(shards, "simulate_chunk", counting)
    settings = dict(episodes=episodes, chunk=1, seed=0, val_fraction=0.2, progress=False)
    generate_dataset(Highway(), out, **settings)  # the CLI's settings, in this process
    unfinished = [(e, e + 1) for e in range(episodes) if shards.shard_name(e) not in recorded]
    assert calls == unfinished
    calls.clear()
    fresh = generate_dataset(Highway(), tmp_path / "uninterrupted", **settings)
    assert len(calls) == episodes
    files = {p.name: p.read_bytes() for p in sorted(out.iterdir())}
    assert files == {p.name: p.read_bytes() for p in sorted(fresh.iterdir())}
