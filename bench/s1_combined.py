"""The S1 study's table with B-PinE variants run later on the same trials.

A group study (`inverse-games evaluate --group S1`) fixes its trials and chunks, so a
planner run later on the same screening with the same chunking plays exactly the same
batches: its rows pair with the first study's trial by trial. This script joins them
and writes the combined S1 figures:

- bench/results/evaluate.json `s1_study` (kept keys: `screened`, `chosen`, `regrouped`,
  `threshold`; replaced: `trials`, `planners`, `paired_p`, `paired`, `reference`,
  `sources`), each planner paired against `--reference`;
- docs/s1_study_table.md, the Markdown tables of the joined rows.

GT's rows must agree between the folders (the same trials in the same batches); planners
of the base folder can be renamed (`--rename OLD=NEW`, e.g. the old default B-PinE).

The measured folders: bench/results/s1_study_state.tar.gz (the S1 study) and
bench/results/s1_merge_state.tar.gz (B-PinE with its default cluster merging, run with
bench/configs/s1_merge.toml; without the screening, which is the S1 study's): `tar xzf
... -C bench/data` both, then

    python bench/s1_combined.py bench/data/s1-episodes bench/data/s1-merge \
        --rename B-PinE=B-PinE+nomerge --rename B-PinE+hedge=B-PinE+nomerge+hedge ...

Usage: python bench/s1_combined.py BASE EXTRA [EXTRA ...] [--rename B-PinE=B-PinE+nomerge]
       [--reference B-PinE]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from inverse_games._io import atomic_path
from inverse_games.evaluation import markdown_table, read_trials_csv, summarise

HERE = Path(__file__).resolve().parent


def _rows(folder: Path) -> list[dict]:
    return read_trials_csv(folder / "study" / "trials.csv")


def combine(base: Path, extras: list[Path], rename: dict[str, str], reference: str):
    rows = [{**r, "planner": rename.get(r["planner"], r["planner"])} for r in _rows(base)]
    gt = {r["trial"]: r for r in rows if r["planner"] == "GT"}
    seen = {(r["trial"], r["planner"]) for r in rows}
    group = json.loads((base / "group.json").read_text())
    for extra in extras:
        other = json.loads((extra / "group.json").read_text())
        if other["trial_ids"] != group["trial_ids"] or other["threshold"] != group["threshold"]:
            raise SystemExit(f"{extra}: another screening than {base}'s")
        for r in _rows(extra):
            if r["planner"] == "GT":
                ref = gt[r["trial"]]
                if (r["min_distance"], r["group"]) != (ref["min_distance"], ref["group"]):
                    raise SystemExit(f"{extra}: GT of trial {r['trial']} differs: other batches")
                continue
            if (r["trial"], r["planner"]) in seen:
                raise SystemExit(f"{extra}: {r['planner']} of trial {r['trial']} twice")
            seen.add((r["trial"], r["planner"]))
            rows.append(r)
    summary = summarise(rows, threshold=group["threshold"], reference=reference)
    s1 = summary["S1"]
    out = {
        "trials": s1["GT"]["trials"],
        "reference": reference,
        "sources": [str(base)] + [str(e) for e in extras],
        "renamed": rename,
        "planners": {
            p: {k: s[k] for k in ("rate", "ci", "trials", "collisions")} for p, s in s1.items()
        },
        "paired_p": {p: s["paired"]["p"] for p, s in s1.items() if "paired" in s},
        "paired": {p: s["paired"] for p, s in s1.items() if "paired" in s},
        "other_group_trials": {g: per["GT"]["trials"] for g, per in summary.items() if g != "S1"},
    }
    return out, markdown_table(summary)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("base", type=Path)
    parser.add_argument("extras", type=Path, nargs="+")
    parser.add_argument("--rename", action="append", default=[])
    parser.add_argument("--reference", default="B-PinE")
    args = parser.parse_args()
    rename = dict(r.split("=", 1) for r in args.rename)
    s1, table = combine(args.base, args.extras, rename, args.reference)
    path = HERE / "results" / "evaluate.json"
    results = json.loads(path.read_text()) if path.is_file() else {}
    results["s1_study"] = {**results.get("s1_study", {}), **s1}
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(results, indent=1) + "\n")
    doc = HERE.parent / "docs" / "s1_study_table.md"
    head = (
        "# The S1 study: every planner on the same S1 trials\n\n"
        f"Joined from {', '.join(s1['sources'])} (`python bench/s1_combined.py`); "
        f"paired against {args.reference}; "
        + (
            "rows of the first folder renamed: "
            + ", ".join(f"{a} as {b}" for a, b in rename.items())
            if rename
            else "no rows renamed"
        )
        + ".\n\n"
    )
    with atomic_path(doc) as tmp:
        tmp.write_text(head + table)
    for p, s in s1["planners"].items():
        pv = s1["paired_p"].get(p)
        print(f"{p:40s} {s['collisions']:4d}/{s['trials']} {100 * s['rate']:5.1f}%  p={pv}")


if __name__ == "__main__":
    main()
