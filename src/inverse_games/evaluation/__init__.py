"""Measuring and reporting the Monte Carlo planning study (paper, "Intersection Scenario
with Partial-State-Only Observations", Monte Carlo evaluation).

From simulated episodes to the paper's numbers:

1. `trial_metrics(scenario, batch)` per planner: minimum inter-agent distance, the ego's
   realised game cost, steering effort, solve failures and the trial group, assigned
   from each trial's ground-truth run by the scenario's hooks (`AbstractScenario.
   agent_positions`, `ego_steering`, `trial_groups`; the intersection's S1/S2/S3 by
   `intersection_groups`: who passes the paths' crossing first; one group `"all"` by
   default).
2. `trial_table({planner: metrics})`: one row per (trial, planner) with the costs
   relative to the same trial's GT run and the collision flag;
   `write_trials_csv` / `read_trials_csv` store it.
3. `summarise(table)`: collision rates with Wilson intervals and distribution
   statistics per group and planner; `markdown_table(summary)` and
   `plot_study(table, summary, folder)` report them.

Example::

    gt = trial_metrics(scenario, gt_batch)
    metrics = {"GT": gt, "B-PinE": trial_metrics(scenario, bpine_batch, groups=gt.group)}
    rows = trial_table(metrics)
    write_trials_csv("trials.csv", rows)
    summary = summarise(rows)
    print(markdown_table(summary))
    plot_study(rows, summary, "figures")
"""

from ..scenarios import (  # the intersection's trial groups, re-exported
    GROUPS,
    box_entry_times,
    conflict_entry_times,
    intersection_groups,
    path_crossing_times,
    turns_left,
)
from ._config import StudyConfig, load_study_config, study_config_from_dict
from ._csv import read_trials_csv, write_trials_csv
from ._group import run_group_study, screen_trials
from ._metrics import (
    IntersectionAdapter,
    StudyAdapter,
    TrialMetrics,
    adapter_for,
    ego_realised_cost,
    trial_metrics,
)
from ._planner_config import (
    FAMILIES,
    PLANNER_PRESETS,
    PlannerConfig,
    planner_from_table,
    planner_preset,
    register_planner_preset,
)
from ._planners import make_planner, make_planners, parse_planner
from ._plots import plot_group, plot_study
from ._result import ScreeningResult, StudyResult
from ._stats import percentile, wilson_interval
from ._study import StudyError, finish_study, run_chunk, run_study, trial_inputs, trial_keys
from ._summary import Summary, markdown_table, summarise
from ._table import COLUMN_TYPES, PLANNERS, TRIAL_COLUMNS, collision_threshold, trial_table

__all__ = [
    "StudyConfig",
    "StudyError",
    "StudyResult",
    "ScreeningResult",
    "finish_study",
    "load_study_config",
    "make_planner",
    "make_planners",
    "parse_planner",
    "FAMILIES",
    "PLANNER_PRESETS",
    "PlannerConfig",
    "planner_from_table",
    "planner_preset",
    "register_planner_preset",
    "trial_keys",
    "run_chunk",
    "run_study",
    "run_group_study",
    "screen_trials",
    "study_config_from_dict",
    "trial_inputs",
    "COLUMN_TYPES",
    "GROUPS",
    "PLANNERS",
    "TRIAL_COLUMNS",
    "IntersectionAdapter",
    "StudyAdapter",
    "Summary",
    "TrialMetrics",
    "adapter_for",
    "box_entry_times",
    "collision_threshold",
    "conflict_entry_times",
    "ego_realised_cost",
    "intersection_groups",
    "markdown_table",
    "path_crossing_times",
    "percentile",
    "plot_group",
    "plot_study",
    "read_trials_csv",
    "summarise",
    "trial_metrics",
    "trial_table",
    "turns_left",
    "wilson_interval",
    "write_trials_csv",
]
