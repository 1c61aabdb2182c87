"""The S1 study's table with B-PinE variants run later on the same trials.

A group study (`inverse-games evaluate --group S1`) fixes its trials and chunks, so a
planner run later on the same screening with the same chunking plays exactly the same
batches: its rows pair with the first study's trial by trial. This script joins them
and writes the combined S1 figures:

- bench/results/evaluate.json `s1_study` (kept keys: `screened`, `chosen`, `regrouped`,
  `threshold`; replaced: `trials`, `planners`, `paired_p`, `paired`, `reference`,
  `sources`), each planner paired against `--reference`;
- docs/s1_study_table.md, the Markdown tables of the joined rows.

GT's rows must agree between the folders (the same trials in the same batches); an extra
folder may hold only the first chunks of the trials (the exact-belief planner's 100).
Planners of the base folder can be renamed (`--rename OLD=NEW`, e.g. the old default
B-PinE), and those of the extra folders (`--rename-extra OLD=NEW`), so that every row
is named by what the planner is today.

`--more-extra FOLDER` adds planners run later on the `--more` trials (a plain study
folder on the same `trial_ids`, bench/configs/s1_more_exact.toml), paired as the extra
folders are: its GT rows must equal the `--more` folders'.

`--more FOLDER` adds trials: a plain study folder (`inverse-games evaluate --config`
with `trial_ids`, bench/configs/s1_more.toml) of further S1 trials of the same
randomisation, screened past the base's (`bench/s1_more.py`), run with the base's
collision threshold; its trials must be new, and its planners are named as they are.

The measured folders: bench/results/s1_study_state.tar.gz (the S1 study),
bench/results/s1_merge_state.tar.gz (B-PinE with cluster merging, run with
bench/configs/s1_merge.toml) and bench/results/s1_observed_state.tar.gz (the default
B-PinE, bench/configs/s1_observed.toml); the last two without the screening, which is
the S1 study's. bench/results/s1_exact_state.tar.gz holds the exact-belief planner's
folders (s1-episodes-exact, s1-more-exact), bench/results/s1_more_state.tar.gz s1-more.
`tar xzf ... -C bench/data` each, then

    python bench/s1_combined.py bench/data/s1-episodes bench/data/s1-merge \
        bench/data/s1-observed bench/data/s1-episodes-exact \
        --rename B-PinE=B-PinE+nomerge+tracked \
        --rename B-PinE+divergence=B-PinE+nomerge+tracked+divergence ... \
        --rename-extra B-PinE=B-PinE+tracked --rename-extra B-PinE+observed=B-PinE \
        --more bench/data/s1-more/study --more-extra bench/data/s1-more-exact/study

(the `...` renames every other B-PinE option of the first folder the same way, as
evaluate.json's `s1_study.renamed` records).

Usage: python bench/s1_combined.py BASE EXTRA [EXTRA ...] [--rename B-PinE=B-PinE+nomerge]
       [--rename-extra OLD=NEW] [--more FOLDER] [--more-extra FOLDER] [--reference B-PinE]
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


def join(rows, gt, seen, extra_rows, extra, rename, same_batches=True) -> float:
    """Append `extra_rows` (from folder `extra`, planners renamed by `rename`) to `rows`:
    their GT rows must equal `gt`'s (the same trials in the same batches; with
    `same_batches=False`, the same trials in the same group, batched otherwise), and no
    trial and planner may come twice (`seen`, updated). Returns the largest difference
    of GT's minimum distance."""
    worst = 0.0
    for r in extra_rows:
        r = {**r, "planner": rename.get(r["planner"], r["planner"])}
        if r["planner"] == "GT":
            ref = gt.get(r["trial"])
            if ref is None or r["group"] != ref["group"]:
                raise SystemExit(f"{extra}: GT of trial {r['trial']} differs: other trials")
            worst = max(worst, abs(r["min_distance"] - ref["min_distance"]))
            if same_batches and r["min_distance"] != ref["min_distance"]:
                raise SystemExit(f"{extra}: GT of trial {r['trial']} differs: other batches")
            continue
        if (r["trial"], r["planner"]) in seen:
            raise SystemExit(f"{extra}: {r['planner']} of trial {r['trial']} twice")
        seen.add((r["trial"], r["planner"]))
        rows.append(r)
    return worst


def combine(
    base: Path,
    extras: list[Path],
    rename: dict[str, str],
    reference: str,
    more=(),
    rename_extra: dict[str, str] | None = None,
    more_extra=(),
):
    rows = [{**r, "planner": rename.get(r["planner"], r["planner"])} for r in _rows(base)]
    rename_extra = rename_extra or {}
    gt = {r["trial"]: r for r in rows if r["planner"] == "GT"}
    seen = {(r["trial"], r["planner"]) for r in rows}
    group = json.loads((base / "group.json").read_text())
    for extra in extras:
        other = json.loads((extra / "group.json").read_text())
        ids = other["trial_ids"]
        if ids != group["trial_ids"][: len(ids)] or other["threshold"] != group["threshold"]:
            raise SystemExit(f"{extra}: another screening than {base}'s")
        join(rows, gt, seen, _rows(extra), extra, rename_extra)
    for folder in more:
        config = json.loads((folder / "study.json").read_text())["settings"]["config"]
        if config["collision_threshold"] != group["threshold"]:
            raise SystemExit(f"{folder}: run with another collision threshold than {base}'s")
        added = read_trials_csv(folder / "trials.csv")
        if {r["trial"] for r in added} & set(gt):
            raise SystemExit(f"{folder}: holds trials of {base}")
        rows += added
        seen |= {(r["trial"], r["planner"]) for r in added}
    # Planners run later on the `--more` trials: their GT rows must be the `--more` ones.
    gt_more = {r["trial"]: r for r in rows if r["planner"] == "GT" and r["trial"] not in gt}
    gt_gap = {}
    for folder in more_extra:
        # Other lockstep batches (chunks of 6, not 12 trials padded to 50): the same
        # trials and groups, GT's arithmetic differing in the last bits or, where a
        # solve lands elsewhere, more (recorded).
        added = read_trials_csv(folder / "trials.csv")
        gt_gap[str(folder)] = join(rows, gt_more, seen, added, folder, rename_extra, False)
    source = f"the smallest GT minimum distance of all {group['screened']} screened trials"
    summary = summarise(
        rows, threshold=group["threshold"], reference=reference, threshold_source=source
    )
    s1 = summary["S1"]
    out = {
        "trials": s1["GT"]["trials"],
        "reference": reference,
        "sources": [str(base)]
        + [str(e) for e in extras]
        + [str(m) for m in more]
        + [str(m) for m in more_extra],
        "renamed": rename,
        "renamed_extra": rename_extra,
        "planners": {
            p: {k: s[k] for k in ("rate", "ci", "trials", "collisions")} for p, s in s1.items()
        },
        "paired_p": {p: s["paired"]["p"] for p, s in s1.items() if "paired" in s},
        "paired": {p: s["paired"] for p, s in s1.items() if "paired" in s},
        "other_group_trials": {g: per["GT"]["trials"] for g, per in summary.items() if g != "S1"},
    }
    if gt_gap:
        out["more_extra_gt_min_distance_max_difference"] = gt_gap
    return out, markdown_table(summary)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("base", type=Path)
    parser.add_argument("extras", type=Path, nargs="+")
    parser.add_argument("--rename", action="append", default=[])
    parser.add_argument("--reference", default="B-PinE")
    parser.add_argument("--rename-extra", action="append", default=[])
    parser.add_argument("--more", type=Path, action="append", default=[])
    parser.add_argument("--more-extra", type=Path, action="append", default=[])
    args = parser.parse_args()
    rename = dict(r.split("=", 1) for r in args.rename)
    extra = dict(r.split("=", 1) for r in args.rename_extra)
    s1, table = combine(
        args.base, args.extras, rename, args.reference, args.more, extra, args.more_extra
    )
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
            "rows renamed: "
            + ", ".join(
                [f"{a} of the first folder as {b}" for a, b in rename.items()]
                + [f"{a} of the others as {b}" for a, b in extra.items()]
            )
            if rename or extra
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
