"""Per-trial metrics on hand-built episodes, against values computed by hand from the
paper's game cost (not through the package's cost function)."""

import dataclasses
import math

import numpy as np
import pytest

from inverse_games.evaluation import (
    IntersectionAdapter,
    TrialMetrics,
    adapter_for,
    trial_metrics,
    trial_table,
)
from inverse_games.scenarios import Highway, Intersection

SCENARIO = Intersection()
EGO_GOAL = (0.15, 0.5)  # lane_width / 4, lane_length / 4
LEFT_GOAL, STRAIGHT_GOAL = (0.45, -0.15), (-0.15, -0.45)


def _two_episodes(make_batch, make_states):
    # Straight north / south motions, 3 steps (4 states).
    ego = np.array(
        [
            [(0.15, -0.6), (0.15, -0.4), (0.15, -0.2), (0.15, 0.0)],
            [(0.15, -0.3), (0.15, -0.1), (0.15, 0.0), (0.15, 0.2)],
        ]
    )
    opp = np.array(
        [
            [(-0.08, 0.7), (-0.08, 0.5), (-0.08, 0.3), (-0.08, 0.1)],
            [(0.05, 0.3), (0.05, 0.1), (0.05, 0.0), (0.05, -0.2)],
        ]
    )
    # Joint controls (ego a, ego steering, opponent a, opponent steering); the
    # opponent's must not enter the ego's cost.
    controls = np.array(
        [
            [(0.1, 0.2, 0.5, 0.5), (0.1, 0.2, -0.5, 0.1), (0.1, 0.2, 0.0, 0.7)],
            [(0.0, -0.1, 0.9, 0.9), (0.05, 0.3, 0.9, 0.9), (0.0, 0.0, 0.9, 0.9)],
        ]
    )
    goals = np.array([[EGO_GOAL, LEFT_GOAL], [EGO_GOAL, STRAIGHT_GOAL]])
    return make_batch(
        make_states(ego, opp),
        controls,
        goals,
        failures=[[True, False, False], [False, False, False]],
        ego_failures=[[False, True, True], [False, False, False]],
        ego_fallback=[[0, 1, 2], [0, 0, 0]],
    )


def test_metrics_match_hand_computation(make_batch, make_states):
    batch = _two_episodes(make_batch, make_states)
    m = trial_metrics(SCENARIO, batch)
    # Episode 0: closest at the last state, 0.15 + 0.08 apart in x and 0.1 in y.
    # Episode 1: level at state 2, 0.15 - 0.05 apart.
    assert m.min_distance == pytest.approx([math.hypot(0.23, 0.1), 0.1], abs=1e-12)

    # Ego cost: sum over the executed steps t = 0..2 of the stage cost at x_{t+1}:
    # (|p - goal|^2 + 0.1 |u|^2 + 400 max(0, 0.16 + 0.0225 - sqrt(d^2 + 1e-4))^3) / 15.
    goal_0 = 0.9**2 + 0.7**2 + 0.5**2  # ego y = -0.4, -0.2, 0.0 against 0.5
    control_0 = 0.1 * 3 * (0.1**2 + 0.2**2)
    # The penalty is off in episode 0: the closest distance 0.25 > 0.1825.
    cost_0 = (goal_0 + control_0) / 15
    goal_1 = 0.6**2 + 0.5**2 + 0.3**2  # ego y = -0.1, 0.0, 0.2
    control_1 = 0.1 * ((-0.1) ** 2 + 0.05**2 + 0.3**2)
    # Penalty only at state 2 (distance 0.1; 0.2236 and 0.4123 at states 1 and 3).
    penalty_1 = 400 * (0.1825 - math.sqrt(0.1**2 + 1e-4)) ** 3
    cost_1 = (goal_1 + control_1 + penalty_1) / 15
    assert m.ego_cost == pytest.approx([cost_0, cost_1], rel=1e-12)

    assert m.steering == pytest.approx([3 * 0.2**2, 0.1**2 + 0.3**2], rel=1e-12)
    np.testing.assert_array_equal(m.ego_failures, [2, 0])
    assert m.ego_failure_rate == pytest.approx([2 / 3, 0.0])
    np.testing.assert_array_equal(m.opponent_failures, [1, 0])
    assert m.opponent_failure_rate == pytest.approx([1 / 3, 0.0])
    np.testing.assert_array_equal(m.ego_brake_steps, [1, 0])
    # Episode 0's opponent turns left, but the cars' paths are parallel (never cross):
    # the fallback S1. Episode 1's goes straight: S3.
    np.testing.assert_array_equal(m.group, ["S1", "S3"])
    # By the box rule the ego enters the crossing (y >= -0.3) at step 1.5, the
    # opponent (y <= 0.3) at step 2: S2.
    box = trial_metrics(SCENARIO, batch, adapter=IntersectionAdapter(SCENARIO, rule="box"))
    np.testing.assert_array_equal(box.group, ["S2", "S3"])


def test_trial_table_relative_to_gt(make_batch, make_states):
    gt = trial_metrics(SCENARIO, _two_episodes(make_batch, make_states))
    other = dataclasses.replace(
        gt,
        min_distance=np.array([0.3, 0.05]),
        ego_cost=2 * gt.ego_cost,
        steering=gt.steering + 1.0,
        group=np.array(["S2", "S2"]),  # its own (wrong) groups: GT's must win
    )
    rows = trial_table({"GT": gt, "B-MAP": other}, trials=[7, 9])
    assert [(r["trial"], r["planner"]) for r in rows] == [
        (7, "GT"),
        (9, "GT"),
        (7, "B-MAP"),
        (9, "B-MAP"),
    ]
    assert [r["group"] for r in rows] == ["S1", "S3", "S1", "S3"]
    b = rows[2:]
    assert [r["relative_cost"] for r in b] == pytest.approx(list(gt.ego_cost), rel=1e-12)
    assert [r["cost_ratio"] for r in b] == pytest.approx([2.0, 2.0])
    assert [r["relative_steering"] for r in b] == pytest.approx([1.0, 1.0])
    assert all(r["relative_cost"] == 0.0 and r["cost_ratio"] == 1.0 for r in rows[:2])
    # Threshold = smallest GT minimum distance (0.1), strict: GT never collides.
    assert [r["collision"] for r in rows] == [False, False, False, True]


def test_trial_table_rejects_mismatch(make_batch, make_states):
    gt = trial_metrics(SCENARIO, _two_episodes(make_batch, make_states))
    with pytest.raises(ValueError, match="ground-truth planner 'GT'"):
        trial_table({"B-MAP": gt})
    short = TrialMetrics(**{f.name: getattr(gt, f.name)[:1] for f in dataclasses.fields(gt)})
    with pytest.raises(ValueError, match="1 trials"):
        trial_table({"GT": gt, "R-MLE": short})


def test_another_scenario_is_measured_by_its_default_hooks(make_batch):
    """The highway has no study rule of its own: its hooks' defaults measure it (each
    car's position is the first half of its `(p, v)` block, the ego's steering its
    control's norm, one group "all")."""
    highway = Highway()
    states = [[(10.0, 5.0, 0.0, 6.0), (11.5, 6.0, 1.8, 6.0), (13.0, 4.0, 3.6, 6.0)]]
    controls = [[(2.0, 0.5), (-1.0, 0.0)]]
    m = trial_metrics(highway, make_batch(states, controls, [(5.0, 8.0)]))
    assert m.min_distance == pytest.approx([9.4])  # the gaps 10, 9.7 and 9.4
    assert m.steering == pytest.approx([2.0**2 + 1.0**2])  # the ego's |a| squared, summed
    np.testing.assert_array_equal(m.group, ["all"])
    assert adapter_for(highway).groups(make_batch(states, controls, [(5.0, 8.0)])) == ["all"]


def test_custom_adapter_for_another_scenario(make_batch):
    highway = Highway()

    class GapAdapter:
        def positions(self, states):
            return states[..., 0:1], states[..., 2:3]

        def steering(self, controls):
            return np.zeros(controls.shape[:-1])

        def groups(self, batch):
            return np.full(batch.n_episodes, "all")

    # One episode, 2 steps: (p, v) of the front (ego) and rear car.
    states = [[(10.0, 5.0, 0.0, 6.0), (11.5, 6.0, 1.8, 6.0), (13.0, 4.0, 3.6, 6.0)]]
    controls = [[(2.0, 0.0), (-1.0, 0.0)]]
    speeds = [(5.0, 8.0)]
    m = trial_metrics(highway, make_batch(states, controls, speeds), adapter=GapAdapter())
    assert m.min_distance == pytest.approx([9.4])
    # Highway stage cost (v - v_desired)^2 + 0.1 a^2 at the states after each step.
    assert m.ego_cost == pytest.approx([(6 - 5) ** 2 + 0.1 * 4 + (4 - 5) ** 2 + 0.1 * 1])
    np.testing.assert_array_equal(m.group, ["all"])
