"""The 1500-trial study's table with a B-PinE run later on the same trials.

A study's trials and chunks are fixed by its seed and chunk size, so a planner run later
with the same ones (`inverse-games evaluate --trials 1500 --planners GT,B-PinE ...`)
plays exactly the same batches: its rows pair with the first study's trial by trial
(GT's rows must agree, which shows it). This joins them and writes:

- bench/results/evaluate.json `collision_rates`, `summary` (every planner paired against
  `--reference`), `study_sources`, `study_renamed`;
- docs/study1500_table.md and docs/img/study1500_S1.png (the S1 group's figure).

Measured (both folders in bench/results/study1500_state.tar.gz, without the
compilation caches and figures; `tar xzf ... -C bench/data`):
bench/data/study1500-episodes (the six planners and B-PinE+paper, with the then default
B-PinE renamed B-PinE+tracked) and bench/data/study1500-observed (GT and the default
B-PinE, `equilibria="observed"`):

    python bench/study_combined.py bench/data/study1500-episodes \
        bench/data/study1500-observed --rename B-PinE=B-PinE+tracked

Usage: python bench/study_combined.py BASE EXTRA [EXTRA ...] [--rename OLD=NEW]
       [--reference B-PinE]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from s1_combined import join  # bench/ is the script's own folder

from inverse_games._io import atomic_path
from inverse_games.evaluation import markdown_table, plot_group, read_trials_csv, summarise

HERE = Path(__file__).resolve().parent


def combine(base: Path, extras: list[Path], rename: dict[str, str], reference: str):
    rows = [
        {**r, "planner": rename.get(r["planner"], r["planner"])}
        for r in read_trials_csv(base / "trials.csv")
    ]
    gt = {r["trial"]: r for r in rows if r["planner"] == "GT"}
    seen = {(r["trial"], r["planner"]) for r in rows}
    first = json.loads((base / "summary.json").read_text())
    stats = next(iter(next(iter(first.values())).values()))
    threshold = stats["threshold"]
    for extra in extras:
        join(rows, gt, seen, read_trials_csv(extra / "trials.csv"), extra, {})
    source = stats.get("threshold_source", f"the smallest GT minimum distance of {len(gt)} trials")
    summary = summarise(rows, threshold=threshold, reference=reference, threshold_source=source)
    return rows, summary


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("base", type=Path)
    parser.add_argument("extras", type=Path, nargs="+")
    parser.add_argument("--rename", action="append", default=[])
    parser.add_argument("--reference", default="B-PinE")
    args = parser.parse_args()
    rename = dict(r.split("=", 1) for r in args.rename)
    rows, summary = combine(args.base, args.extras, rename, args.reference)
    path = HERE / "results" / "evaluate.json"
    results = json.loads(path.read_text()) if path.is_file() else {}
    results["summary"] = summary
    results["collision_rates"] = {
        g: {p: {k: s[k] for k in ("rate", "ci", "trials")} for p, s in per.items()}
        for g, per in summary.items()
    }
    results["study_sources"] = [str(args.base)] + [str(e) for e in args.extras]
    results["study_renamed"] = rename
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(results, indent=1) + "\n")
    with atomic_path(HERE.parent / "docs" / "study1500_table.md") as tmp:
        tmp.write_text(markdown_table(summary))
    plot_group(rows, summary, "S1", HERE.parent / "docs" / "img" / "study1500_S1.png")
    for g, per in summary.items():
        for p, s in per.items():
            pv = s.get("paired", {}).get("p")
            print(f"{g} {p:24s} {s['collisions']:4d}/{s['trials']} {100 * s['rate']:5.2f}%  p={pv}")


if __name__ == "__main__":
    main()
