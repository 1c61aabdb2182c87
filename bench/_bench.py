"""What every bench script shares: the machine it measured on, where it writes, its
smoke setting.

Every script takes `--out DIR` (where its JSON goes; default bench/results/), `--work DIR`
(datasets, runs and study folders it makes or resumes; default bench/data/, git-ignored)
and `--smoke` (its smallest setting, for tests/test_bench_smoke.py: seconds, figures
meaningless, and nothing written to bench/results/ or docs/ unless `--out` says so).
The names the scripts need that the package does not export are imported in
bench/_private.py only, so that there is one place to change when they move.
"""

from __future__ import annotations

import json
import os
import platform
from pathlib import Path

import jax

from inverse_games._io import atomic_path  # no public atomic writer (bench/README.md)

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
RESULTS = HERE / "results"
WORK = HERE / "data"


def cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def machine() -> dict:
    """What the figures were measured on (every bench writes it into its JSON)."""
    return {
        "cpu": cpu_name(),
        "cores": os.cpu_count(),
        "jax": jax.__version__,
        "backend": jax.default_backend(),
        "python": platform.python_version(),
    }


def add_common_arguments(parser) -> None:
    """`--out`, `--work` and `--smoke` (module doc)."""
    parser.add_argument("--out", type=Path, default=RESULTS, help="folder of the JSON")
    parser.add_argument("--work", type=Path, default=WORK, help="datasets, runs, studies")
    parser.add_argument("--smoke", action="store_true", help="the smallest setting (tests)")


def start(args) -> None:
    """Call after parsing: a smoke run shares the test session's compiled programs
    (`$INVERSE_GAMES_COMPILE_CACHE`, which the tests set); a measured run compiles
    everything itself, so that its compile times are what a first run sees."""
    folder = os.environ.get("INVERSE_GAMES_COMPILE_CACHE")
    if args.smoke and folder and folder != "off":
        from inverse_games import enable_compile_cache

        enable_compile_cache(folder)


def figures_dir(args) -> Path:
    """docs/img/, or `--out`/img for a smoke run (never the shipped figures)."""
    return args.out / "img" if args.smoke else ROOT / "docs" / "img"


def write_json(path: Path, results: dict, indent: int = 1) -> None:
    """`results` to `path` whole and atomically (no reader sees half a file)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(results, indent=indent) + "\n")
    print(f"wrote {path}")
