"""What the studies return: result objects over the study folder's summary."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from ._summary import Summary, markdown_table

# A collision threshold from fewer of the study's own GT trials than this is noisy: it
# is the minimum of that many distances, and its rates are not comparable with a study
# that uses the scenario's stored threshold (0.0917 for the intersection, 6950 trials).
MIN_OWN_GT_TRIALS = 100


@dataclasses.dataclass(frozen=True)
class StudyResult:
    """A finished study (`run_study`, `run_group_study`, `finish_study`).

    Attributes:
        folder: the study folder (`trials.csv`, `summary.json`, `table.md`, figures).
        summary: per group (`S1`, `S2`, `S3`, `all`) and planner, the statistics of
            `summarise`: `trials`, `collisions`, `rate`, Wilson `ci`, the distance,
            cost and steering percentiles, `threshold` and `threshold_source`, and the
            paired comparison with B-PinE where both ran.
        threshold: the collision threshold (length units): `min_distance < threshold`
            is a collision.
        threshold_source: where it comes from, in words.
    """

    folder: Path
    summary: Summary
    threshold: float
    threshold_source: str

    @property
    def groups(self) -> list[str]:
        return list(self.summary)

    def stats(self, group: str, planner: str) -> dict:
        """The statistics of one planner in one group; `KeyError` naming what exists."""
        if group not in self.summary:
            raise KeyError(f"no group {group!r} in the study (groups: {self.groups})")
        if planner not in self.summary[group]:
            raise KeyError(
                f"no planner {planner!r} in group {group!r} (planners: {list(self.summary[group])})"
            )
        return self.summary[group][planner]

    def rate(self, group: str, planner: str) -> float:
        """The collision rate of `planner` in `group` (a fraction)."""
        return float(self.stats(group, planner)["rate"])

    def table(self) -> str:
        """The study's tables in Markdown (`markdown_table`, as in `table.md`)."""
        return markdown_table(self.summary)


@dataclasses.dataclass(frozen=True)
class ScreeningResult:
    """What `screen_trials` found.

    Attributes:
        group: the group screened for.
        trial_ids: the first `target` trials of the group, in order.
        screened: GT trials run.
        threshold: the smallest GT minimum distance of all of them.
    """

    group: str
    trial_ids: tuple[int, ...]
    screened: int
    threshold: float
