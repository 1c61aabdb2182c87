"""Simulation benchmark: the paper's 700-episode intersection dataset.

Writes bench/results/simulate.json with
- dataset_700_s: wall time of `generate_dataset(Intersection(), episodes=700)` (53,200
  receding-horizon steps, the default chunks: 4 x 175 episodes in lockstep, one process
  per CPU), including compilation;
- episode_steps_per_s: 53,200 / dataset_700_s;
- solve_failures: steps whose solve failed (the fallback was applied), and the episodes
  they fell in; failed_step_fraction = solve_failures / 53,200; the smallest distance
  between the cars over all episodes.

With `--collision hard` the same for `Intersection(collision="hard")` (distance >= d_min a
shared constraint), written to bench/results/simulate_hard.json.

Another `--episodes` prints its figures only. `--smoke` (tests/test_bench_smoke.py): 2
episodes of 20 steps in this process, written (as dataset_2_s) to `--out`.

Usage: python bench/simulate.py [--episodes N] [--collision hard] [--out DIR] [--smoke]
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)
import numpy as np  # noqa: E402

from inverse_games.data import generate_dataset, load_dataset  # noqa: E402
from inverse_games.scenarios import Intersection  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _bench import add_common_arguments, machine, start, write_json  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--episodes", type=int, default=700)
    parser.add_argument(
        "--chunk", type=int, default=None, help="default: balanced, <= 200 episodes, >= 4 chunks"
    )
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument(
        "--collision",
        choices=("soft", "hard"),
        default="soft",
        help="collision avoidance of the scenario (hard: writes simulate_hard.json)",
    )
    add_common_arguments(parser)
    args = parser.parse_args()
    start(args)
    if args.smoke:
        args.episodes, args.workers = 2, 1
    scenario = Intersection(collision=args.collision)
    folder = Path(tempfile.mkdtemp(prefix="ig-bench-dataset-"))
    try:
        t0 = time.perf_counter()
        generate_dataset(
            scenario,
            folder / "data",
            episodes=args.episodes,
            chunk=args.chunk,
            seed=0,
            progress=False,
            workers=args.workers,
            steps=20 if args.smoke else None,
        )
        wall = time.perf_counter() - t0
        data = load_dataset(folder / "data")
        eps = data.episodes("all")
        steps = args.episodes * (20 if args.smoke else scenario.episode_steps)
        states = eps["states"]
        dist = np.linalg.norm(states[:, :, :2] - states[:, :, 4:6], axis=-1).min(axis=1)
        results = {
            "machine": machine(),
            "episodes": args.episodes,
            "chunk": data.manifest["chunk"],
            "workers": args.workers,
            "simulation_steps": steps,
            "dataset_700_s" if args.episodes == 700 else f"dataset_{args.episodes}_s": wall,
            "episode_steps_per_s": steps / wall,
            "windows": data.n_windows,
            "solve_failures": int(eps["failures"].sum()),
            "failed_step_fraction": float(eps["failures"].mean()),
            "episodes_with_failures": int((eps["failures"].sum(axis=1) > 0).sum()),
            "min_distance_over_episodes": float(dist.min()),
            "min_distance_percentile_1": float(np.percentile(dist, 1)),
        }
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    for k, v in results.items():
        print(f"{k}: {v}")
    if args.episodes == 700 or args.smoke:
        name = "simulate.json" if args.collision == "soft" else "simulate_hard.json"
        results["collision"] = args.collision
        write_json(args.out / name, results, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
