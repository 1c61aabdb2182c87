"""More S1 trials for the S1 study: screen past its trials, run every planner on the next.

The S1 study (bench/configs/s1_study.toml) chose the first 400 S1 trials of its
screening; its planners' run put a few of them in another group, leaving fewer than 400.
This screens further trials of the same randomisation (a copy of the study's screening,
continued: the first 400 stay the same), takes the next `--extra` S1 trials, and runs the
planners of `--planners` on them with the study's collision threshold, as a plain study
(`inverse-games evaluate --config`, `trial_ids` and `collision_threshold` set) whose
config is written to bench/configs/s1_more.toml. bench/s1_combined.py `--more` joins it.

Usage: python bench/s1_more.py BASE OUT [--extra 12] [--workers 2]
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)  # as `inverse-games evaluate`: the same trials
from inverse_games.evaluation import screen_trials  # noqa: E402
from inverse_games.scenarios import Intersection  # noqa: E402

HERE = Path(__file__).resolve().parent
# The paper's six, the paper's B-PinE and the default B-PinE's predecessor (the options
# measured on the first 400 trials only are not run again: their rows keep their trials).
PLANNERS = ["GT", "B-PinE", "B-MAP", "R-MLE", "BP-MLE", "St-BP", "B-PinE+paper", "B-PinE+tracked"]


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("base", type=Path, help="the S1 study's folder")
    parser.add_argument("out", type=Path)
    parser.add_argument("--extra", type=int, default=12)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--run", default="pretrained:intersection")
    args = parser.parse_args()
    group = json.loads((args.base / "group.json").read_text())
    n = len(group["trial_ids"])
    if not (args.out / "screen.json").is_file():  # continue the study's screening
        args.out.mkdir(parents=True, exist_ok=True)
        shutil.copy(args.base / "screen.json", args.out / "screen.json")
        shutil.copytree(args.base / "screen", args.out / "screen")
    settings = group["config"]
    found = screen_trials(
        Intersection(),
        args.out,
        target=n + args.extra,
        seed=settings["seed"],
        chunk=settings["chunk"],
        steps=settings["steps"],
        workers=args.workers,
    )
    if found["trial_ids"][:n] != group["trial_ids"]:
        raise SystemExit(f"{args.out}: the screening's first {n} S1 trials are not the study's")
    ids = found["trial_ids"][n:]
    config = HERE / "configs" / "s1_more.toml"
    config.write_text(
        "# The S1 trials after the S1 study's first 400 (bench/s1_more.py), every planner,\n"
        "# the study's collision threshold (its screening's, not these trials' own).\n"
        "[study]\n"
        f"chunk = {settings['chunk']}\n"
        f"trials = {len(ids)}\n"
        f"trial_ids = {ids}\n"
        f"collision_threshold = {group['threshold']!r}\n"
        f"planners = {json.dumps(PLANNERS)}\n"
    )
    cmd = [sys.executable, "-c", "import sys; from inverse_games.cli import main; sys.exit(main())"]
    cmd += ["evaluate", "--run", args.run, "--config", str(config)]
    cmd += ["--out", str(args.out / "study")]
    subprocess.run(cmd + ["--workers", str(args.workers), "--quiet"], check=True)


if __name__ == "__main__":
    main()
