"""MCPLIB-style test problems: every (problem, start) solved; writes bench/results/mcplib.json.

The problems and their standard starting points are `inverse_games.solver.mcplib.PROBLEMS`
(Kojima-Shindo, Josephy, Mathiesen, two Nash-Cournot oligopolies, Billups, Colville's
dual, a random LCP; sources in each problem's `reference`). Each is solved by `solve_mcp`
with `DenseStructure()` and the default `SemismoothNewton()` in float64, one compilation
per problem shared by its starts.

Figures, per row (one row per (problem, start)):
- converged: result `successful` AND the natural residual recomputed in numpy from the
  problem's formula is <= 1e-8.
- result: the solver's result code name; iterations: Newton iterations.
- residual: the independent numpy natural residual `|z - clip(z - F(z), l, u)|_inf` at
  the returned point.
- known_solution: whether the point is the published solution (or one of them; for
  Mathiesen a point of the solution ray); null where no value is published (`nash`,
  `lcp100`: tests/solver/test_mcplib.py checks them against independent references).
- solve_ms: wall time of one solve after compilation (single call, so indicative only).
- path: PATH's published result for this (problem, start) from
  `mcplib.PUBLISHED_PATH`, null where none is recorded (today: none, see that docstring).

mcplib_solved_fraction: converged rows / all rows.

`--smoke`: the first problem's first start only (tests/test_bench_smoke.py).

Usage: python bench/mcplib.py [--no-write] [--out DIR] [--smoke]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)
import equinox as eqx  # noqa: E402
import numpy as np  # noqa: E402

from inverse_games import RESULTS, DenseStructure, SemismoothNewton, solve_mcp  # noqa: E402
from inverse_games.solver import mcplib  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _bench import add_common_arguments, machine, start, write_json  # noqa: E402

_RESULT_NAMES = (
    "successful",
    "max_iterations_reached",
    "line_search_failed",
    "nonfinite",
    "invalid_input",
)


def result_name(result) -> str:
    code = int(np.asarray(result._value))
    for name in _RESULT_NAMES:
        if code == int(np.asarray(getattr(RESULTS, name)._value)):
            return name
    return str(result)


@eqx.filter_jit
def solve(F, lower, upper, z0):
    return solve_mcp(F, lower=lower, upper=upper, z0=z0, structure=DenseStructure())


def known_solution(problem, z) -> bool | None:
    if problem.name == "mathiesen":
        return mcplib.is_mathiesen_solution(z)
    if not problem.solutions:
        return None
    atol = max(problem.solution_atol, 1e-7)
    return any(np.allclose(z, s, atol=atol, rtol=0) for s in problem.solutions)


def run(smoke: bool = False) -> list[dict]:
    """One row per (problem, start) (module doc); `smoke`: the first pair only."""
    rows = []
    problems = mcplib.PROBLEMS[:1] if smoke else mcplib.PROBLEMS
    for problem in problems:
        for label, z0 in problem.starts[:1] if smoke else problem.starts:
            sol = solve(problem.F, problem.lower, problem.upper, z0)
            jax.block_until_ready(sol)
            t0 = time.perf_counter()
            sol = solve(problem.F, problem.lower, problem.upper, z0)
            jax.block_until_ready(sol)
            elapsed = time.perf_counter() - t0
            z = np.asarray(sol.z, dtype=np.float64)
            res = problem.residual(z)
            name = result_name(sol.result)
            rows.append(
                {
                    "problem": problem.name,
                    "n": problem.n,
                    "start": label,
                    "converged": bool(name == "successful" and res <= 1e-8),
                    "result": name,
                    "iterations": int(sol.iterations),
                    "residual": res,
                    "known_solution": known_solution(problem, z),
                    "inside_box": bool(np.all(z >= problem.lower) and np.all(z <= problem.upper)),
                    "solve_ms": 1e3 * elapsed,
                    "path": mcplib.PUBLISHED_PATH.get((problem.name, label)),
                    "known_failure": mcplib.KNOWN_FAILURES.get((problem.name, label)),
                }
            )
    return rows


def print_table(rows: list[dict]) -> None:
    head = (
        f"{'problem':<10}{'n':>4}  {'start':<10}{'conv':<6}{'result':<24}"
        f"{'iters':>6}{'residual':>11}  {'known':<6}{'PATH (published)'}"
    )
    print(head)
    print("-" * len(head))
    for r in rows:
        path = r["path"]
        path_txt = "n/a" if path is None else json.dumps(path)
        known = "-" if r["known_solution"] is None else ("yes" if r["known_solution"] else "no")
        print(
            f"{r['problem']:<10}{r['n']:>4}  {r['start']:<10}{'yes' if r['converged'] else 'NO':<6}"
            f"{r['result']:<24}{r['iterations']:>6}{r['residual']:>11.2e}  {known:<6}{path_txt}"
        )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--no-write", action="store_true", help="print only")
    add_common_arguments(parser)
    args = parser.parse_args()
    start(args)
    rows = run(args.smoke)
    print_table(rows)
    solved = sum(r["converged"] for r in rows)
    fraction = solved / len(rows)
    print(f"mcplib_solved_fraction: {fraction:.3f} ({solved}/{len(rows)})")
    results = {
        "machine": machine(),
        "solver": repr(SemismoothNewton()),
        "structure": "DenseStructure",
        "dtype": "float64",
        "convergence": "result successful and numpy natural residual <= 1e-8",
        "published_path_source": (
            "none recorded: see inverse_games.solver.mcplib.PUBLISHED_PATH docstring"
        ),
        "mcplib_solved_fraction": fraction,
        "solved": solved,
        "total": len(rows),
        "rows": rows,
    }
    if not args.no_write:
        write_json(args.out / "mcplib.json", results, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
