"""Collision avoidance benchmark: the paper's soft penalty against the hard constraint.

Simulates the first `--episodes` episodes of the dataset (the keys of
`generate --seed 0`, `scenario.sample_episodes`), full 76 steps, ground truth (both cars
play the true game), for
- `soft`: `Intersection()`, the paper's cubic penalty (the default);
- `hard`: `Intersection(collision="hard")`, `dist >= d_min` a shared constraint, no
  penalty (the variational GNE);
- `hard_with_penalty`: the shared constraint with the paper's penalty kept in the costs
  (only measured here, to decide whether the hard mode should keep it).

Writes bench/results/collision.json with, per variant: the smallest distance between the
cars' centres over all episodes and steps (true states), the steps closer than `d_min`
(the hard constraint touches it to rounding, 1e-11) and closer than `d_min - 1e-6`, the
episodes closer than `d_min - 1e-6`, the failed steps (`EpisodeBatch.failures`)
and the episodes they fell in, the Newton iterations, and the wall time of the simulation
(`simulate_s`, compiled beforehand by a 1-step run, whose time including compilation is
`compile_s`).

`--smoke` (tests/test_bench_smoke.py): one episode of 3 steps.

Usage: python bench/collision.py [--episodes N] [--out DIR] [--smoke]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)
import numpy as np  # noqa: E402

from inverse_games.data import episode_keys  # noqa: E402
from inverse_games.games import Player, TrajectoryGame  # noqa: E402
from inverse_games.scenarios import Intersection  # noqa: E402
from inverse_games.simulation import simulate  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _bench import add_common_arguments, machine, start, write_json  # noqa: E402
from _private import _GoalCost, _Separation  # noqa: E402


class _HardWithPenalty(Intersection):
    """The hard constraint with the paper's soft penalty kept in both costs."""

    def game(self) -> TrajectoryGame:
        hard = Intersection(collision="hard").game()
        soft_costs = Intersection(collision="soft")
        players = tuple(
            Player(
                dynamics=p.dynamics,
                cost=_GoalCost(soft_costs, i),
                constraints=p.constraints,
                state_bounds=p.state_bounds,
                control_bounds=p.control_bounds,
            )
            for i, p in enumerate(hard.players)
        )
        return TrajectoryGame(
            players=players, horizon=hard.horizon, shared_constraints=_Separation(self)
        )


def run(scenario: Intersection, x0, params, steps: int | None = None) -> dict:
    t0 = time.perf_counter()
    jax.block_until_ready(simulate(scenario, x0, params, steps=1).states)
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    batch = simulate(scenario, x0, params, steps=steps)
    states = np.asarray(jax.block_until_ready(batch.states))
    wall = time.perf_counter() - t0
    dist = np.linalg.norm(states[:, :, :2] - states[:, :, 4:6], axis=-1)  # (E, S + 1)
    failures = np.asarray(batch.failures)
    left = np.asarray(params[:, 1, 0]) > 0  # left-turn goals lie east of the centre
    d_min = scenario.d_min
    closest = dist.min(axis=1)
    return {
        "min_distance": float(dist.min()),
        "min_distance_left_turn": float(closest[left].min()) if left.any() else None,
        "min_distance_straight": float(closest[~left].min()) if (~left).any() else None,
        "steps_below_d_min": int((dist < d_min).sum()),
        "steps_below_d_min_minus_1e-6": int((dist < d_min - 1e-6).sum()),
        "episodes_below_d_min_minus_1e-6": int((closest < d_min - 1e-6).sum()),
        "failed_steps": int(failures.sum()),
        "episodes_with_failures": int(failures.any(axis=1).sum()),
        "steps_below_d_min_in_episodes_without_failures": int(
            (dist[~failures.any(axis=1)] < d_min - 1e-6).sum()
        ),
        "iterations_median": float(np.median(np.asarray(batch.iterations))),
        "iterations_mean": float(np.mean(np.asarray(batch.iterations))),
        "compile_s": compile_s,
        "simulate_s": wall,
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=100)
    add_common_arguments(parser)
    args = parser.parse_args()
    start(args)
    steps = 3 if args.smoke else None
    if args.smoke:
        args.episodes = 1

    variants = {
        "soft": Intersection(),
        "hard": Intersection(collision="hard"),
        "hard_with_penalty": _HardWithPenalty(collision="hard"),
    }
    x0, params = Intersection().sample_episodes(episode_keys(0, 0, args.episodes))
    n_left = int((np.asarray(params[:, 1, 0]) > 0).sum())
    results = {
        "machine": machine(),
        "episodes": args.episodes,
        "left_turn_episodes": n_left,
        "steps": steps or Intersection().episode_steps,
        "d_min": Intersection().d_min,
    }
    for name, scenario in variants.items():
        results[name] = run(scenario, x0, params, steps)
        print(name, json.dumps(results[name], indent=2), flush=True)
    write_json(args.out / "collision.json", results, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
