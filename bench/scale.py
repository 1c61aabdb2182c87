"""Every core and every run: what the compilation cache and the chunking save.

Writes bench/results/scale.json with, measured side by side in one run on this machine:
- cli_first_run_startup_s / cli_second_run_startup_s: seconds from the start of
  `inverse-games generate --episodes 2` to its first simulated step (the progress bar's
  first count), with an empty persistent compilation cache and then with the one the
  first run filled (`$INVERSE_GAMES_COMPILE_CACHE`, a fresh folder); target <= 10 for
  the second. Both whole-process times too.
- study_12_trials_min_cold / study_12_trials_min: wall minutes of a 12-trial
  `inverse-games evaluate --workers 2` (the paper's six planners), first with the cache
  the generate runs left and then again into a new folder, with the cache the first
  study filled; target <= 3 for the second. `study_12_trials_chunks` says how the
  trials were split (12 trials on 2 workers: 2 chunks).

- train_step_ms / batch_games_per_s, each `{"1": .., "all": ..}`, and their ratios
  `train_step_speedup_all_devices` / `batch_speedup_all_devices` (targets >= 1.6): one ELBO
  training step of 128 windows (512 solves, from zeros) and 1024 cold intersection games,
  in two fresh processes, with one CPU device and with one per core
  (`$INVERSE_GAMES_CPU_DEVICES`; bench/_scale_devices.py);
- simulate_episode_steps_per_s `{"1": .., "all": ..}` and simulate_speedup_all_devices:
  64 episodes x 30 closed-loop steps in lockstep, as the episode fit replays them.
- train_to_plateau_min (`--part train`, not in `all`): whole-process wall minutes of
  `inverse-games train` with its defaults (the episodes method, every device) on the
  700-episode intersection dataset bench/vae.py uses (bench/data/intersection-700-noise0.01,
  made if missing); standing target <= 30, from 50.5 on one device. `train_run` gives
  the run's episode-fit seconds and losses beside the shipped model's
  (`pretrained:intersection-episodes`, one device).

Usage: python bench/scale.py [--out DIR] [--part all|cli|devices|train] (about 15 minutes
on 2 cores, and 30 more for `train`; one part keeps the others' figures from the existing
scale.json)
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

from inverse_games._io import atomic_path

HERE = Path(__file__).resolve().parent
# A progress bar's count after its first step: "| 1/152 [" (tqdm), in either label.
FIRST_STEP = re.compile(r"\|\s*[1-9]\d*/\d+ \[")


def timed_command(cmd: list[str], env: dict) -> dict:
    """Run `cmd`; the seconds to its first progress count and to its exit."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    first: list[float] = []
    tail: list[str] = []

    def watch():
        buf = ""
        while chunk := proc.stderr.read1(4096):
            buf = (buf + chunk.decode(errors="replace"))[-4096:]
            if not first and FIRST_STEP.search(buf):
                first.append(time.perf_counter() - t0)
        tail.append(buf)

    reader = threading.Thread(target=watch, daemon=True)
    reader.start()
    out = proc.stdout.read().decode(errors="replace")
    proc.wait()
    reader.join()
    total = time.perf_counter() - t0
    if proc.returncode != 0:
        sys.exit(f"{' '.join(cmd)} failed ({proc.returncode}):\n{out}\n{''.join(tail)}")
    return {"first_step_s": first[0] if first else None, "process_s": total}


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--out", type=Path, default=HERE / "data" / "scale")
    parser.add_argument("--part", choices=("all", "cli", "devices", "train"), default="all")
    args = parser.parse_args()
    sys.path.insert(0, str(HERE))
    from solver import machine

    out = HERE / "results" / "scale.json"
    result = json.loads(out.read_text()) if out.is_file() and args.part != "all" else {}
    result["machine"] = machine()
    if args.part in ("all", "cli"):
        result.update(cli_figures(args.out))
    if args.part in ("all", "devices"):
        result.update(device_figures(args.out))
    if args.part == "train":
        result.update(train_figures(HERE / "data" / "scale-train"))
    result.pop("not_measured", None)
    print(json.dumps(result, indent=1))
    with atomic_path(out) as tmp:
        tmp.write_text(json.dumps(result, indent=1) + "\n")
    print(f"wrote {out}")
    return 0


def device_figures(folder: Path) -> dict:
    """One device against one per core, each in a fresh process (module doc)."""
    from inverse_games import _devices
    from inverse_games.data import generate_dataset
    from inverse_games.scenarios import Intersection

    data = folder / "devices-data"
    generate_dataset(Intersection(), data, episodes=12, seed=0, workers=1)
    sides = {}
    for name, count in (("1", 1), ("all", _devices.core_count())):
        env = {**os.environ, _devices.ENV: str(count), "INVERSE_GAMES_COMPILE_CACHE": "off"}
        env.pop("XLA_FLAGS", None)
        done = subprocess.run(
            [sys.executable, str(HERE / "_scale_devices.py"), str(data)],
            env=env, capture_output=True, text=True,
        )  # fmt: skip
        if done.returncode != 0:
            sys.exit(f"_scale_devices.py with {count} device(s) failed:\n{done.stderr[-3000:]}")
        sides[name] = json.loads(done.stdout.strip().splitlines()[-1])
        print(f"{count} device(s): {sides[name]}")
    return {
        "devices_all": sides["all"]["devices"],
        "train_step_ms": {k: v["train_step_ms"] for k, v in sides.items()},
        "train_step_loss": {k: v["train_step_loss"] for k, v in sides.items()},
        "train_step_speedup_all_devices": sides["1"]["train_step_ms"]
        / sides["all"]["train_step_ms"],
        "batch_games_per_s": {k: v["batch_games_per_s"] for k, v in sides.items()},
        "batch_speedup_all_devices": sides["all"]["batch_games_per_s"]
        / sides["1"]["batch_games_per_s"],
        "simulate_episode_steps_per_s": {
            k: v["simulate_episode_steps_per_s"] for k, v in sides.items()
        },
        "simulate_speedup_all_devices": sides["all"]["simulate_episode_steps_per_s"]
        / sides["1"]["simulate_episode_steps_per_s"],
    }


def train_figures(folder: Path) -> dict:
    """`inverse-games train` with its defaults on the paper's dataset (module doc)."""
    from inverse_games import _devices
    from inverse_games.data import generate_dataset
    from inverse_games.inference import pretrained
    from inverse_games.scenarios import Intersection

    data = HERE / "data" / "intersection-700-noise0.01"
    if not (data / "manifest.json").is_file():  # bench/vae.py's dataset
        generate_dataset(
            Intersection(), data, episodes=700, seed=0, workers=2, observation_noise=0.01
        )
    if folder.exists():  # a fresh run: a resumed one would not time the whole training
        shutil.rmtree(folder)
    folder.mkdir(parents=True)
    env = {**os.environ}
    env.pop(_devices.ENV, None)
    cmd = ["inverse-games", "train", "--data", str(data), "--out", str(folder / "run")]
    timing = timed_command(cmd, env)
    print(f"train: {timing}")

    def summary(info: dict) -> dict:
        last = info["history"][-1]
        keep = ("episode_fit_s", "epoch_s", "episodes_fitted", "episodes_used")
        out = {k: last[k] for k in keep if k in last}
        out |= {k: last[k] for k in ("train_loss", "val_loss", "devices") if k in last}
        return out

    return {
        "train_to_plateau_min": timing["process_s"] / 60,
        "train_devices": _devices.core_count(),
        "train_run": {
            "all_devices": summary(json.loads((folder / "run" / "run.json").read_text())),
            "shipped_one_device": summary(pretrained("intersection-episodes").info),
        },
    }


def cli_figures(folder: Path) -> dict:
    """Second-run start and small studies with the compilation cache (module doc)."""
    if folder.exists():
        shutil.rmtree(folder)
    folder.mkdir(parents=True)
    env = {**os.environ, "INVERSE_GAMES_COMPILE_CACHE": str(folder / "cache")}
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    gen = ["inverse-games", "generate", "--episodes", "2", "--seed", "0"]
    runs = {}
    for name in ("first", "second"):
        runs[name] = timed_command([*gen, "--out", str(folder / f"data-{name}")], env)
        print(f"generate, {name} run: {runs[name]}")
    study = ["inverse-games", "evaluate", "--run", "pretrained:intersection", "--trials", "12"]
    study += ["--workers", "2"]
    studies = {}
    for name in ("cold", "warm"):
        studies[name] = timed_command([*study, "--out", str(folder / f"study-{name}")], env)
        print(f"12-trial study, {name}: {studies[name]}")
    info = json.loads((folder / "study-warm" / "study.json").read_text())
    return {
        "cli_first_run_startup_s": runs["first"]["first_step_s"],
        "cli_second_run_startup_s": runs["second"]["first_step_s"],
        "cli_generate_process_s": {k: v["process_s"] for k, v in runs.items()},
        "study_12_trials_min_cold": studies["cold"]["process_s"] / 60,
        "study_12_trials_min": studies["warm"]["process_s"] / 60,
        "study_12_trials_chunks": len(info["chunks"]),
        "study_12_trials_chunk": info["settings"]["config"]["chunk"],
    }


if __name__ == "__main__":
    sys.exit(main())
