"""Summary statistics, Markdown tables, CSV files and figures of a synthetic trial table
whose rates and percentiles are known by construction."""

import math

import numpy as np
import pytest

from inverse_games.evaluation import (
    TRIAL_COLUMNS,
    collision_threshold,
    markdown_table,
    plot_study,
    read_trials_csv,
    summarise,
    write_trials_csv,
)


def _row(trial, planner, group, min_distance, relative_cost=0.0, **extra):
    row = {
        "trial": trial,
        "planner": planner,
        "group": group,
        "min_distance": min_distance,
        "ego_cost": 1.0 + relative_cost,
        "relative_cost": relative_cost,
        "cost_ratio": 1.0 + relative_cost,
        "steering": 0.5,
        "relative_steering": 0.0,
        "ego_failures": 0,
        "ego_failure_rate": 0.0,
        "opponent_failures": 0,
        "opponent_failure_rate": 0.0,
        "ego_brake_steps": 0,
        "collision": False,
    }
    row.update(extra)
    return row


def synthetic_table():
    """Trials 0-9 in S1, 10-13 in S2, 14-15 in S3. The smallest GT distance is 0.10."""
    rows = []
    for i in range(10):
        rows.append(_row(i, "GT", "S1", 0.10 + 0.01 * i))
    rows += [_row(i, "GT", "S2", 0.2) for i in range(10, 14)]
    rows += [_row(i, "GT", "S3", 0.3) for i in range(14, 16)]
    # B-MAP in S1: 3 of 10 below 0.10 (0.10 itself is no collision: strict), relative
    # costs 1..10, an ego failure rate of 0.2 in half the trials.
    d = [0.05, 0.08, 0.099, 0.10, 0.11, 0.12, 0.13, 0.14, 0.15, 0.16]
    for i in range(10):
        rows.append(_row(i, "B-MAP", "S1", d[i], float(i + 1), ego_failure_rate=0.2 * (i % 2)))
    rows += [_row(10 + i, "B-MAP", "S2", x) for i, x in enumerate([0.2, 0.2, 0.2, 0.09])]
    rows += [_row(i, "B-MAP", "S3", 0.3) for i in (14, 15)]
    rows += [_row(i, "R-MLE", "S1", 0.01) for i in range(10)]  # all collide
    return rows


def test_summary_rates_and_statistics():
    table = synthetic_table()
    assert collision_threshold(table) == 0.10
    s = summarise(table)
    assert list(s) == ["S1", "S2", "S3"]
    assert list(s["S1"]) == ["GT", "B-MAP", "R-MLE"]
    assert "R-MLE" not in s["S2"]

    b = s["S1"]["B-MAP"]
    assert (b["trials"], b["collisions"], b["rate"]) == (10, 3, 0.3)
    assert b["ci"] == pytest.approx([0.1077913, 0.6032219], abs=1e-7)  # Wilson 3/10
    assert b["threshold"] == 0.10
    # Relative costs 1..10: linear-interpolation percentiles at h = 9 q / 100.
    assert b["relative_cost_median"] == pytest.approx(5.5)
    assert b["relative_cost_p5"] == pytest.approx(1.45)
    assert b["relative_cost_p95"] == pytest.approx(9.55)
    # Sorted distances d: p5 at h = 0.45 between 0.05 and 0.08.
    assert b["min_distance_p5"] == pytest.approx(0.05 + 0.45 * 0.03)
    assert b["min_distance_median"] == pytest.approx(0.115)
    assert b["ego_failure_rate"] == pytest.approx(0.1)
    assert b["steering_mean"] == pytest.approx(0.5)

    for g in s:
        assert s[g]["GT"]["collisions"] == 0  # the threshold is GT's smallest distance
    assert (s["S2"]["B-MAP"]["collisions"], s["S2"]["B-MAP"]["trials"]) == (1, 4)
    assert s["S1"]["R-MLE"]["rate"] == 1.0
    assert s["S1"]["R-MLE"]["ci"][1] == 1.0


def test_summary_accepts_columns_and_explicit_threshold():
    rows = synthetic_table()
    columns = {c: [r[c] for r in rows] for c in TRIAL_COLUMNS}
    assert summarise(columns) == summarise(rows)
    # Threshold 0.2: GT's S1 trials (0.10..0.19) now all collide; S2's 0.2 do not.
    s = summarise(rows, threshold=0.2)
    assert s["S1"]["GT"]["collisions"] == 10
    assert s["S2"]["GT"]["collisions"] == 0
    # Only the required columns: the other statistics are NaN.
    minimal = [{k: r[k] for k in ("planner", "group", "min_distance")} for r in rows]
    m = summarise(minimal)["S1"]["B-MAP"]
    assert m["collisions"] == 3 and math.isnan(m["relative_cost_median"])


def test_summary_errors():
    no_gt = [r for r in synthetic_table() if r["planner"] != "GT"]
    with pytest.raises(ValueError, match="no 'GT' rows"):
        summarise(no_gt)
    assert summarise(no_gt, threshold=0.1)["S1"]["B-MAP"]["collisions"] == 3
    with pytest.raises(ValueError, match="empty"):
        summarise([])
    with pytest.raises(ValueError, match="min_distance"):
        summarise([{"planner": "GT", "group": "S1"}])


def test_markdown_table_contains_the_numbers():
    text = markdown_table(summarise(synthetic_table()))
    lines = text.splitlines()
    header = next(line for line in lines if line.startswith("| group | GT"))
    assert header == "| group | GT | B-MAP | R-MLE |"
    s1 = next(line for line in lines if line.startswith("| S1 | 0"))
    assert "0.00% [0.00%, 27.75%] (10)" in s1
    assert "30.00% [10.78%, 60.32%] (10)" in s1
    assert "100.00% [72.25%, 100.00%] (10)" in s1
    s2 = next(line for line in lines if line.startswith("| S2 | 0"))
    assert "25.00% [4.56%, 69.94%] (4)" in s2 and s2.endswith("| – |")
    assert "minimum distance < 0.1: the smallest GT minimum distance of these 16 trials;" in text
    dist = next(line for line in lines if line.startswith("| S1 | B-MAP |"))
    cells = [c.strip() for c in dist.strip("|").split("|")]
    assert cells[2:6] == ["0.115", "0.0635", "5.5", "9.55"]


def test_csv_round_trip_is_exact(tmp_path):
    rng = np.random.default_rng(0)
    rows = synthetic_table()
    specials = [0.1 + 0.2, 1e-300, -0.0, math.inf, -math.inf, math.nan, 5e-324]
    for i, row in enumerate(rows):
        row["ego_cost"] = float(rng.standard_normal() * 10.0 ** rng.integers(-8, 8))
        row["relative_steering"] = specials[i % len(specials)]
        row["collision"] = bool(i % 3 == 0)
        row["ego_failures"] = np.int64(i)  # numpy integers are written as integers
        row["group"] = "S1, with comma"
    path = write_trials_csv(tmp_path / "out" / "trials.csv", rows)
    back = read_trials_csv(path)
    assert len(back) == len(rows)
    for a, b in zip(rows, back, strict=True):
        assert list(b) == list(TRIAL_COLUMNS)
        for c in TRIAL_COLUMNS:
            want = int(a[c]) if c == "ego_failures" else a[c]
            assert type(b[c]) is type(want), c
            if isinstance(want, float):
                # Bit-exact: equal (or both NaN) with the same sign (-0.0 stays -0.0).
                assert b[c] == want or (math.isnan(b[c]) and math.isnan(want)), c
                assert math.copysign(1.0, b[c]) == math.copysign(1.0, want), c
            else:
                assert b[c] == want, c
    assert [f.name for f in (tmp_path / "out").iterdir()] == ["trials.csv"]  # no temp


def test_csv_errors_name_file_and_line(tmp_path):
    path = write_trials_csv(tmp_path / "t.csv", synthetic_table()[:3])
    text = path.read_text()
    lines = text.splitlines()

    bad = tmp_path / "bad.csv"
    bad.write_text("\n".join([lines[0], lines[1], lines[2].replace(",0.11,", ",abc,", 1)]))
    with pytest.raises(ValueError, match=r"bad\.csv:3: column 'min_distance': 'abc'"):
        read_trials_csv(bad)

    bad.write_text(lines[0].replace("min_distance", "distance") + "\n" + lines[1])
    with pytest.raises(ValueError, match=r"bad\.csv:1: wrong header"):
        read_trials_csv(bad)

    bad.write_text("\n".join([lines[0], lines[1], lines[2] + ",extra"]))
    with pytest.raises(ValueError, match=r"bad\.csv:3: 16 fields, expected 15"):
        read_trials_csv(bad)

    bad.write_text("\n".join([lines[0], lines[1][:-1] + "yes"]))
    with pytest.raises(ValueError, match=r"bad\.csv:2: column 'collision'"):
        read_trials_csv(bad)

    bad.write_text("")
    with pytest.raises(ValueError, match="empty file"):
        read_trials_csv(bad)

    # A row with a missing column is refused and the existing file is left untouched.
    broken = synthetic_table()[:2]
    del broken[1]["steering"]
    with pytest.raises(ValueError, match=r"row 1 lacks the columns \['steering'\]"):
        write_trials_csv(path, broken)
    assert path.read_text() == text


def test_figures_are_written(tmp_path):
    table = synthetic_table()
    summary = summarise(table)
    paths = plot_study(table, summary, tmp_path / "figs")
    assert [p.name for p in paths] == ["study_S1.png", "study_S2.png", "study_S3.png"]
    for p in paths:
        data = p.read_bytes()
        assert len(data) > 1000 and data[:8] == b"\x89PNG\r\n\x1a\n"
    # A group with only the GT run still gets a figure (its relative panels say so).
    gt_only = [r for r in table if r["planner"] == "GT"]
    (p,) = plot_study(gt_only, summarise(gt_only), tmp_path / "gt")[:1]
    assert p.stat().st_size > 1000


def test_paired_comparisons_against_b_pine_in_the_summary_and_table():
    """Collisions of two planners on the same trials: the summary's paired entry is the
    2 x 2 table's discordant counts with the exact McNemar p-value (scipy's binomial
    test) and the rate difference."""
    from scipy.stats import binomtest

    from inverse_games.evaluation import markdown_table, summarise

    rows = []
    hit_ref = [True] * 2 + [False] * 38  # B-PinE collides in 2 trials of 40
    hit_other = [True] * 12 + [False] * 28  # R-MLE in 12, including B-PinE's 2
    for t in range(40):
        rows.append({"trial": t, "planner": "GT", "group": "S1", "min_distance": 1.0})
        rows.append(
            {
                "trial": t,
                "planner": "B-PinE",
                "group": "S1",
                "min_distance": 0.05 if hit_ref[t] else 1.0,
            }
        )
        rows.append(
            {
                "trial": t,
                "planner": "R-MLE",
                "group": "S1",
                "min_distance": 0.05 if hit_other[t] else 1.0,
            }
        )
    summary = summarise(rows, threshold=0.1)
    paired = summary["S1"]["R-MLE"]["paired"]
    assert (paired["only_first"], paired["only_second"], paired["n"]) == (10, 0, 40)
    assert abs(paired["p"] - binomtest(0, 10, 0.5).pvalue) < 1e-12
    assert abs(paired["difference"] - 10 / 40) < 1e-12 and paired["ci"][0] > 0
    assert "paired" not in summary["S1"]["B-PinE"]
    table = markdown_table(summary)
    assert "Paired with B-PinE" in table and "| S1 | R-MLE | 40 | 10 | 0 |" in table
