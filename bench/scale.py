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
- train_to_plateau_min (the `train` part): whole-process wall minutes of
  `inverse-games train` with its defaults (the episodes method, every device) on the
  700-episode intersection dataset bench/vae.py uses (bench/data/intersection-700-noise0.01,
  made if missing); standing target <= 30, from 50.5 on one device. `train_run` gives
  the run's episode-fit seconds and losses beside the shipped model's
  (`pretrained:intersection-episodes`, one device).

The file is written whole from the parts of the call (`--parts`, default all three: about
15 minutes on 2 cores for cli and devices, 30 more for train); a call with fewer parts
writes a file with fewer figures. `--smoke` (tests/test_bench_smoke.py): the cli part
with one 1-episode generate and one 1-trial GT study of 3 steps (the second runs'
figures None), and the devices part
with a 5-episode dataset of 20 steps, 4 games, 4 episodes of 3 steps and an ELBO step
of 4 windows, on every device only (the speedups None; no train part).

Usage: python bench/scale.py [--parts cli,devices,train] [--work DIR] [--out DIR] [--smoke]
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

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from _bench import add_common_arguments, machine, start, write_json  # noqa: E402
from _private import _devices  # noqa: E402

PARTS = ("cli", "devices", "train")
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
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--parts", "--part", default=",".join(PARTS), help=f"comma-separated, of {','.join(PARTS)}"
    )
    add_common_arguments(parser)
    args = parser.parse_args()
    start(args)
    parts = args.parts.split(",")
    if unknown := set(parts) - set(PARTS):
        parser.error(f"--parts: unknown {sorted(unknown)} (known: {', '.join(PARTS)})")
    if args.smoke:
        parts = [p for p in parts if p != "train"]
    result = {"machine": machine(), "parts": parts}
    if "cli" in parts:
        result.update(cli_figures(args.work / "scale", args.smoke))
    if "devices" in parts:
        result.update(device_figures(args.work / "scale", args.smoke))
    if "train" in parts:
        result.update(train_figures(args.work / "scale-train", args.work))
    print(json.dumps(result, indent=1))
    write_json(args.out / "scale.json", result)
    return 0


def device_figures(folder: Path, smoke: bool = False) -> dict:
    """One device against one per core, each in a fresh process (module doc)."""
    from inverse_games.data import generate_dataset
    from inverse_games.scenarios import Intersection

    data = folder / "devices-data"
    episodes, steps = (5, 20) if smoke else (12, None)  # smoke: one validation episode
    generate_dataset(Intersection(), data, episodes=episodes, seed=0, workers=1, steps=steps)
    sides = {}
    # The smoke setting runs the side with every device only (the ratios are then None).
    pairs = (("1", 1), ("all", _devices.core_count()))
    for name, count in pairs[1:] if smoke else pairs:
        env = {**os.environ, _devices.ENV: str(count), "INVERSE_GAMES_COMPILE_CACHE": "off"}
        env.pop("XLA_FLAGS", None)
        done = subprocess.run(
            [sys.executable, str(HERE / "_scale_devices.py"), str(data)]
            + (["--smoke"] if smoke else []),
            env=env, capture_output=True, text=True,
        )  # fmt: skip
        if done.returncode != 0:
            sys.exit(f"_scale_devices.py with {count} device(s) failed:\n{done.stderr[-3000:]}")
        sides[name] = json.loads(done.stdout.strip().splitlines()[-1])
        print(f"{count} device(s): {sides[name]}")

    def per_side(key: str) -> dict:
        return {k: v[key] for k, v in sides.items()}

    def speedup(key: str, faster_is_less: bool = False) -> float | None:
        if "1" not in sides:
            return None
        one, every = sides["1"][key], sides["all"][key]
        return one / every if faster_is_less else every / one

    return {
        "devices_all": sides["all"]["devices"],
        "train_step_ms": per_side("train_step_ms"),
        "train_step_loss": per_side("train_step_loss"),
        "train_step_speedup_all_devices": speedup("train_step_ms", faster_is_less=True),
        "batch_games_per_s": per_side("batch_games_per_s"),
        "batch_speedup_all_devices": speedup("batch_games_per_s"),
        "simulate_episode_steps_per_s": per_side("simulate_episode_steps_per_s"),
        "simulate_speedup_all_devices": speedup("simulate_episode_steps_per_s"),
    }


def train_figures(folder: Path, work: Path) -> dict:
    """`inverse-games train` with its defaults on the paper's dataset (module doc)."""
    from inverse_games.data import generate_dataset
    from inverse_games.inference import pretrained
    from inverse_games.scenarios import Intersection

    data = work / "intersection-700-noise0.01"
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


def cli_figures(folder: Path, smoke: bool = False) -> dict:
    """Second-run start and small studies with the compilation cache (module doc)."""
    if folder.exists():
        shutil.rmtree(folder)
    folder.mkdir(parents=True)
    env = {**os.environ, "INVERSE_GAMES_COMPILE_CACHE": str(folder / "cache")}
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    gen = ["inverse-games", "generate", "--episodes", "1" if smoke else "2", "--seed", "0"]
    runs = {}
    for name in ("first",) if smoke else ("first", "second"):
        runs[name] = timed_command([*gen, "--out", str(folder / f"data-{name}")], env)
        print(f"generate, {name} run: {runs[name]}")
    study = ["inverse-games", "evaluate", "--run", "pretrained:intersection", "--workers", "2"]
    study += ["--trials", "1", "--planners", "GT", "--steps", "3"] if smoke else ["--trials", "12"]
    studies = {}
    for name in ("warm",) if smoke else ("cold", "warm"):
        studies[name] = timed_command([*study, "--out", str(folder / f"study-{name}")], env)
        print(f"study, {name}: {studies[name]}")
    info = json.loads((folder / "study-warm" / "study.json").read_text())
    return {
        "cli_first_run_startup_s": runs["first"]["first_step_s"],
        "cli_second_run_startup_s": runs["second"]["first_step_s"] if "second" in runs else None,
        "cli_generate_process_s": {k: v["process_s"] for k, v in runs.items()},
        "study_12_trials_min_cold": studies["cold"]["process_s"] / 60
        if "cold" in studies
        else None,
        "study_12_trials_min": studies["warm"]["process_s"] / 60,
        "study_12_trials_chunks": len(info["chunks"]),
        "study_12_trials_chunk": info["settings"]["config"]["chunk"],
    }


if __name__ == "__main__":
    sys.exit(main())
