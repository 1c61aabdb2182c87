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

Not measured yet (the sharded training and batched solves are not built):
`train_step_speedup_all_devices`, `batch_speedup_all_devices`.

Usage: python bench/scale.py [--out DIR] (about 10 minutes on 2 cores)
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
    args = parser.parse_args()
    sys.path.insert(0, str(HERE))
    from solver import machine

    if args.out.exists():
        shutil.rmtree(args.out)
    args.out.mkdir(parents=True)
    env = {**os.environ, "INVERSE_GAMES_COMPILE_CACHE": str(args.out / "cache")}
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    gen = ["inverse-games", "generate", "--episodes", "2", "--seed", "0"]
    runs = {}
    for name in ("first", "second"):
        runs[name] = timed_command([*gen, "--out", str(args.out / f"data-{name}")], env)
        print(f"generate, {name} run: {runs[name]}")
    study = ["inverse-games", "evaluate", "--run", "pretrained:intersection", "--trials", "12"]
    study += ["--workers", "2"]
    studies = {}
    for name in ("cold", "warm"):
        studies[name] = timed_command([*study, "--out", str(args.out / f"study-{name}")], env)
        print(f"12-trial study, {name}: {studies[name]}")
    info = json.loads((args.out / "study-warm" / "study.json").read_text())
    result = {
        "machine": machine(),
        "cli_first_run_startup_s": runs["first"]["first_step_s"],
        "cli_second_run_startup_s": runs["second"]["first_step_s"],
        "cli_generate_process_s": {k: v["process_s"] for k, v in runs.items()},
        "study_12_trials_min_cold": studies["cold"]["process_s"] / 60,
        "study_12_trials_min": studies["warm"]["process_s"] / 60,
        "study_12_trials_chunks": len(info["chunks"]),
        "study_12_trials_chunk": info["settings"]["config"]["chunk"],
        "not_measured": ["train_step_speedup_all_devices", "batch_speedup_all_devices"],
    }
    print(json.dumps(result, indent=1))
    out = HERE / "results" / "scale.json"
    with atomic_path(out) as tmp:
        tmp.write_text(json.dumps(result, indent=1) + "\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
