"""bench/evaluate.py's studies: which study folders make its collision figures, how a
missing one is run, and how folders run at different times on the same trials are joined.

A study's trials and chunks are fixed by its seed and chunk size (a group study's by its
screening), so a planner run later with the same ones plays exactly the same batches:
its rows pair with the first folder's trial by trial, and GT's rows must agree (checked).

Two layouts of the work folder (default bench/data/, git-ignored) are read:

- the *archived* one, the folders measured for bench/results/evaluate.json as it is
  (extract them from git history, bench/README.md says how). They were run over several
  weeks while the library's default B-PinE changed twice, so each folder records how its
  rows' planner names map to today's (`Source.rename`): `ARCHIVED_1500` (the paper's six
  and B-PinE+paper, plus the default B-PinE run later) and `ARCHIVED_S1` (the S1 study,
  B-PinE's options, the exact belief, and 12 further S1 trials screened past the first
  400 because the planners' runs regrouped a few). How each was made is the comment of
  its config in bench/configs/ (the names as they were then).
- the *fresh* one, used when the archived base folder is absent: one study per section
  with every planner under today's name (`FRESH_1500`, `FRESH_S1`), run by
  `inverse-games evaluate` here if missing (resumed if interrupted).
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

from inverse_games.evaluation import markdown_table, plot_group, read_trials_csv, summarise

HERE = Path(__file__).resolve().parent
CLI = "import sys; from inverse_games.cli import main; sys.exit(main())"  # `-m` would warn


@dataclass(frozen=True)
class Source:
    """One study folder (relative to the work folder) and its part in a section.

    `role`: "base" (the first; its trials, threshold and screening are the section's),
    "extra" (other planners on the base's trials and chunks: rows paired, GT must agree),
    "more" (further trials of the same randomisation, run with the base's threshold) or
    "more_extra" (other planners on the "more" trials, batched otherwise: GT must be the
    same trials and groups). `rename`: planner names of its rows when it ran -> today's.
    """

    folder: str
    role: str = "base"
    rename: dict[str, str] = field(default_factory=dict)


PAPER = "GT,B-PinE,B-MAP,R-MLE,BP-MLE,St-BP,B-PinE+paper"
PLANNERS_1500 = PAPER + ",B-PinE+tracked"
_OPTIONS = ("divergence", "hedge", "medoid", "divergence+hedge", "divergence+hedge+medoid")
PLANNERS_S1 = ",".join(
    [PLANNERS_1500, "B-PinE+nomerge+tracked"] + [f"B-PinE+nomerge+tracked+{o}" for o in _OPTIONS]
)
ARCHIVED_1500 = (
    Source("study1500-episodes", rename={"B-PinE": "B-PinE+tracked"}),
    Source("study1500-observed", "extra"),
)
FRESH_1500 = (Source("study1500"),)
_S1_BASE = {"B-PinE": "B-PinE+nomerge+tracked"} | {
    f"B-PinE+{o}": f"B-PinE+nomerge+tracked+{o}" for o in _OPTIONS
}
_S1_LATER = {"B-PinE": "B-PinE+tracked", "B-PinE+observed": "B-PinE"}
ARCHIVED_S1 = (
    Source("s1-episodes", rename=_S1_BASE),
    Source("s1-merge", "extra", _S1_LATER),
    Source("s1-observed", "extra", _S1_LATER),
    Source("s1-episodes-exact", "extra", _S1_LATER),
    Source("s1-more/study", "more"),
    Source("s1-more-exact/study", "more_extra", _S1_LATER),
)
FRESH_S1 = (Source("s1"), Source("s1-exact", "extra"))


def layout(work: Path, archived: tuple[Source, ...], fresh: tuple[Source, ...]):
    """The archived layout where its base folder is in `work` (then all of it must be),
    else the fresh one."""
    if not (work / archived[0].folder).is_dir():
        return fresh
    missing = [s.folder for s in archived if not (work / s.folder).is_dir()]
    if missing:
        raise SystemExit(f"{work}: the archived study folders {missing} are missing")
    return archived


def shown(path: Path) -> str:
    """`path` relative to the repository where it lies in it (as evaluate.json names it)."""
    try:
        return str(path.resolve().relative_to(HERE.parent))
    except ValueError:
        return str(path)


def evaluate(args: list[str]) -> None:
    """`inverse-games evaluate ARGS` in a fresh process (resumes a folder it finds)."""
    subprocess.run([sys.executable, "-c", CLI, "evaluate", *args, "--quiet"], check=True)


def run_fresh_1500(work: Path, run: str, trials: int, workers: int, planners: str, steps):
    folder = work / FRESH_1500[0].folder
    if (folder / "summary.json").is_file():
        return
    extra = [] if steps is None else ["--steps", str(steps)]
    evaluate(
        ["--run", run, "--trials", str(trials), "--planners", planners]
        + ["--threshold", "from-gt", "--workers", str(workers), "--out", str(folder), *extra]
    )


def run_fresh_s1(work: Path, run: str, target: int, exact: int, workers: int) -> None:
    """The S1 study (every planner) and the exact belief on its first `exact` trials (the
    same screening, so its chunks are the study's first: bench/configs/s1_exact.toml)."""
    base, other = (work / s.folder for s in FRESH_S1)
    if not (base / "study" / "summary.json").is_file():
        evaluate(
            ["--run", run, "--group", "S1", "--group-trials", str(target)]
            + ["--planners", PLANNERS_S1, "--workers", str(workers), "--out", str(base)]
        )
    if exact > 0 and not (other / "study" / "summary.json").is_file():
        if not (other / "screen.json").is_file():
            other.mkdir(parents=True, exist_ok=True)
            shutil.copy(base / "screen.json", other / "screen.json")
            shutil.copytree(base / "screen", other / "screen")
        config = HERE / "configs" / "s1_exact.toml"
        evaluate(
            ["--run", run, "--group", "S1", "--group-trials", str(exact), "--config", str(config)]
            + ["--workers", str(workers), "--out", str(other)]
        )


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


def _renamed(rows, rename):
    return [{**r, "planner": rename.get(r["planner"], r["planner"])} for r in rows]


def plain_section(work: Path, sources: tuple[Source, ...], docs: Path | None) -> dict:
    """The whole-randomisation study's figures (evaluate.json's top-level study keys)
    from `sources` (a plain study folder first, then extras on its trials)."""
    base = work / sources[0].folder
    rows = _renamed(read_trials_csv(base / "trials.csv"), sources[0].rename)
    gt = {r["trial"]: r for r in rows if r["planner"] == "GT"}
    seen = {(r["trial"], r["planner"]) for r in rows}
    first = json.loads((base / "summary.json").read_text())
    stats = next(iter(next(iter(first.values())).values()))
    info = json.loads((base / "study.json").read_text())
    seconds: dict[str, float] = {}
    for source in sources:
        folder = work / source.folder
        if source.role != "base":
            join(rows, gt, seen, read_trials_csv(folder / "trials.csv"), folder, source.rename)
        chunks = json.loads((folder / "study.json").read_text())["chunks"]
        for entry in chunks.values():
            for p, s in entry["seconds"].items():
                p = source.rename.get(p, p)
                if source.role == "base" or p != "GT":  # GT's time is the base's
                    seconds[p] = seconds.get(p, 0.0) + s
    source_text = stats.get(
        "threshold_source", f"the smallest GT minimum distance of {len(gt)} trials"
    )
    summary = summarise(rows, threshold=stats["threshold"], threshold_source=source_text)
    trials = int(info["settings"]["config"]["trials"])
    minutes = info["wall_s"] / 60
    out = {"study_trials": trials, "study_min": minutes}
    if trials == 1500:
        out["study_1500_min"] = minutes
    else:  # a smaller study: say so, and scale its wall time (linear in trials)
        out["study_1500_min_extrapolated"] = minutes * 1500 / trials
    out |= {
        "study_workers": info.get("workers"),
        "study_planner_cpu_min": {p: s / 60 for p, s in seconds.items()},
        "collision_threshold": stats["threshold"],
        "collision_rates": {
            g: {p: {k: s[k] for k in ("rate", "ci", "trials")} for p, s in per.items()}
            for g, per in summary.items()
        },
        "summary": summary,
        "study_sources": [shown(work / s.folder) for s in sources],
        "study_renamed": {k: v for s in sources for k, v in s.rename.items()},
    }
    for source in sources[1:]:  # the later runs' own wall time (not in study_min)
        later = json.loads((work / source.folder / "study.json").read_text())
        out["study_rerun"] = {
            "folder": shown(work / source.folder),
            "planners": later["settings"]["config"]["planners"],
            "wall_min": later["wall_s"] / 60,
            "workers": later.get("workers"),
        }
    if docs is not None:
        docs.joinpath("img").mkdir(parents=True, exist_ok=True)
        docs.joinpath("study1500_table.md").write_text(markdown_table(summary))
        if "S1" in summary:
            plot_group(rows, summary, "S1", docs / "img" / "study1500_S1.png")
    return out


def _group_rows(folder: Path) -> list[dict]:
    """A group study folder's rows (its study in study/), or a plain folder's."""
    study = folder / "study" if (folder / "group.json").is_file() else folder
    return read_trials_csv(study / "trials.csv")


def s1_section(work: Path, sources: tuple[Source, ...], docs: Path | None) -> dict:
    """evaluate.json's `s1_study` from `sources` (a group study folder first; extras on
    its screening, further trials, planners on those), every planner paired against
    B-PinE; docs/s1_study_table.md its tables."""
    base = work / sources[0].folder
    group = json.loads((base / "group.json").read_text())
    rows = _renamed(_group_rows(base), sources[0].rename)
    gt = {r["trial"]: r for r in rows if r["planner"] == "GT"}
    seen = {(r["trial"], r["planner"]) for r in rows}
    gt_more: dict = {}
    gap = {}
    for source in sources[1:]:
        folder = work / source.folder
        if source.role == "extra":
            other = json.loads((folder / "group.json").read_text())
            ids = other["trial_ids"]
            if ids != group["trial_ids"][: len(ids)] or other["threshold"] != group["threshold"]:
                raise SystemExit(f"{folder}: another screening than {base}'s")
            join(rows, gt, seen, _group_rows(folder), folder, source.rename)
        elif source.role == "more":
            config = json.loads((folder / "study.json").read_text())["settings"]["config"]
            if config["collision_threshold"] != group["threshold"]:
                raise SystemExit(f"{folder}: run with another threshold than {base}'s")
            added = _renamed(read_trials_csv(folder / "trials.csv"), source.rename)
            if {r["trial"] for r in added} & set(gt):
                raise SystemExit(f"{folder}: holds trials of {base}")
            rows += added
            seen |= {(r["trial"], r["planner"]) for r in added}
            gt_more |= {r["trial"]: r for r in added if r["planner"] == "GT"}
        else:  # "more_extra": other lockstep batches, GT equal to rounding (recorded)
            added = read_trials_csv(folder / "trials.csv")
            gap[shown(folder)] = join(rows, gt_more, seen, added, folder, source.rename, False)
    text = f"the smallest GT minimum distance of all {group['screened']} screened trials"
    summary = summarise(rows, threshold=group["threshold"], threshold_source=text)
    s1 = summary["S1"]
    first = {s.folder: s.rename for s in sources[:1]}
    later = {k: v for s in sources[1:] for k, v in s.rename.items()}
    out = {
        "trials": s1["GT"]["trials"],
        "screened": group["screened"],
        "chosen": len(group["trial_ids"]),
        "regrouped": len(group["regrouped"]),
        "threshold": group["threshold"],
        "reference": "B-PinE",
        "sources": [shown(work / s.folder) for s in sources],
        "renamed": first[sources[0].folder],
        "renamed_extra": later,
        "planners": {
            p: {k: s[k] for k in ("rate", "ci", "trials", "collisions")} for p, s in s1.items()
        },
        "paired_p": {p: s["paired"]["p"] for p, s in s1.items() if "paired" in s},
        "paired": {p: s["paired"] for p, s in s1.items() if "paired" in s},
        "other_group_trials": {g: per["GT"]["trials"] for g, per in summary.items() if g != "S1"},
    }
    if gap:
        out["more_extra_gt_min_distance_max_difference"] = gap
    if docs is not None:
        docs.mkdir(parents=True, exist_ok=True)
        names = [f"{a} of the first folder as {b}" for a, b in out["renamed"].items()]
        names += [f"{a} of the others as {b}" for a, b in later.items()]
        head = (
            "# The S1 study: every planner on the same S1 trials\n\n"
            f"Joined from {', '.join(out['sources'])} (`python bench/evaluate.py`, its "
            "`s1` part); paired against B-PinE; "
            + ("rows renamed: " + ", ".join(names) if names else "no rows renamed")
            + ".\n\n"
        )
        docs.joinpath("s1_study_table.md").write_text(head + markdown_table(summary))
    return out
