"""Grouping of intersection trials (S1/S2/S3) on constructed trajectories."""

import numpy as np
import pytest

from inverse_games.evaluation import (
    box_entry_times,
    conflict_entry_times,
    intersection_groups,
    path_crossing_times,
    turns_left,
)
from inverse_games.scenarios import Intersection

SCENARIO = Intersection()  # lane_width 0.6: the crossing is |x|, |y| <= 0.3
LEFT, STRAIGHT = (0.45, -0.15), (-0.15, -0.45)
EGO_GOAL = (0.15, 0.5)


def test_box_entry_times_by_hand():
    h = 0.3
    xy = np.array(
        [
            # Enters on the segment from y = -0.35 to -0.2: at s = 0.05 / 0.15 = 1/3.
            [(0.15, -0.5), (0.15, -0.35), (0.15, -0.2)],
            # Starts inside.
            [(0.0, 0.0), (0.5, 0.5), (0.9, 0.9)],
            # Never enters.
            [(0.5, -1.0), (0.5, 0.0), (0.5, 1.0)],
            # Stands still on the boundary from state 1 (closed square).
            [(0.3, 0.9), (0.3, 0.3), (0.3, 0.3)],
        ]
    )
    t = box_entry_times(xy, h)
    assert t == pytest.approx([1 + 1 / 3, 0.0, np.inf, 1.0], abs=1e-12)


def test_box_entry_times_corner_cut_between_outside_states():
    # Both states outside (max(|x|, |y|) = 0.44); on the segment x <= 0.3 from
    # s = 0.14 / 0.3 and y <= 0.3 until s = 0.16 / 0.3: it enters at s = 0.14 / 0.3,
    # here in the second segment (after a first one that stays outside).
    xy = np.array([[(0.9, 0.14), (0.44, 0.14), (0.14, 0.44)]])
    assert box_entry_times(xy, 0.3) == pytest.approx([1 + 0.14 / 0.3], abs=1e-12)
    # 0.02 further out, x <= 0.3 only from s = 0.16 / 0.3, when y has left: a miss.
    assert np.isinf(box_entry_times(xy + 0.02, 0.3)[0])


def test_path_crossing_times_by_hand():
    a = np.array(
        [
            [(0.0, -1.0), (0.0, 0.0), (0.0, 1.0)],  # north, 1 per step
            [(0.0, -1.0), (0.0, 0.0), (0.0, 1.0)],
            [(0.0, -1.0), (0.0, 1.0), (0.0, -1.0)],  # up and down again: two crossings
        ]
    )
    b = np.array(
        [
            # East along y = 0.5: a is there at 1.5 (segment 1, s = 0.5), b at 0.5.
            [(-1.0, 0.5), (1.0, 0.5), (1.0, 0.5)],
            # Parallel to a (and standing still): no crossing.
            [(1.0, -1.0), (1.0, 1.0), (1.0, 1.0)],
            # Standing west, then east along y = -0.5 at step 1 -> 2 (u = 0.5): a passes
            # y = -0.5 first at 0.25 and again at 1.75; the first along a's path counts.
            [(-1.0, -0.5), (-1.0, -0.5), (1.0, -0.5)],
        ]
    )
    t_a, t_b = path_crossing_times(a, b)
    assert t_a == pytest.approx([1.5, np.inf, 0.25], abs=1e-12)
    assert t_b == pytest.approx([0.5, np.inf, 1.5], abs=1e-12)


def _left_turn(y0, n_rows=7):
    """Ego north along x = 0.15 at 0.1 per step from `y0`; the opponent south along
    x = -0.08, then east along y = -0.15, crossing x = 0.15 at step 2 + 0.05 / 0.2."""
    ego = np.stack([np.full(n_rows, 0.15), y0 + 0.1 * np.arange(n_rows)], axis=-1)
    opp = np.array([(-0.08, 0.3), (-0.08, 0.0), (0.1, -0.15), (0.3, -0.15), (0.45, -0.15)])
    opp = np.concatenate([opp, np.repeat(opp[-1:], n_rows - len(opp), axis=0)])
    return ego, opp


def test_crossing_rule_groups_from_who_passes_first(make_batch, make_states):
    cases = [
        (_left_turn(-0.5), LEFT),  # ego at y = -0.15 at step 3.5, after 2.25: S1
        (_left_turn(-0.3), LEFT),  # ego there at 1.5, first: S2
        (_left_turn(-0.3), STRAIGHT),  # the same motion, opponent goes straight: S3
        ((np.tile([0.15, -0.9], (7, 1)), _left_turn(0.0)[1]), LEFT),  # no crossing: S1
    ]
    ego = np.stack([c[0][0] for c in cases])
    opp = np.stack([c[0][1] for c in cases])
    goals = np.array([[EGO_GOAL, c[1]] for c in cases])
    batch = make_batch(make_states(ego, opp), np.zeros((len(cases), 6, 4)), goals)
    t_ego, t_opp = path_crossing_times(ego, opp)
    assert t_ego == pytest.approx([3.5, 1.5, 1.5, np.inf], abs=1e-12)
    assert t_opp == pytest.approx([2.25, 2.25, 2.25, np.inf], abs=1e-12)
    np.testing.assert_array_equal(intersection_groups(SCENARIO, batch), ["S1", "S2", "S3", "S1"])


def _episodes(make_batch, make_states, ego_y, opp_y, goals):
    ego = np.stack([np.full_like(ego_y, 0.15), ego_y], axis=-1)
    opp = np.stack([np.full_like(opp_y, -0.08), opp_y], axis=-1)
    n_ep, n_rows = ego_y.shape
    goals = np.array([[EGO_GOAL, g] for g in goals])
    return make_batch(make_states(ego, opp), np.zeros((n_ep, n_rows - 1, 4)), goals)


def test_box_rule_groups_from_who_enters_first(make_batch, make_states):
    steps = np.arange(6) * 0.1
    ego_y = np.stack(
        [
            -0.6 + steps,  # enters (y = -0.3) at step 3
            -0.45 + steps,  # step 1.5
            -0.45 + steps,  # step 1.5 (opponent goes straight)
            -0.9 + 0 * steps,  # never (stands still)
            -(0.5 - steps),  # step 2: the opponent's mirror image, an exact tie
            -0.45 + steps,  # step 1.5, the opponent never arrives
        ]
    )
    opp_y = np.stack(
        [
            0.5 - steps,  # enters (y = 0.3) at step 2: first, S1
            0.5 - steps,  # step 2: after the ego, S2
            0.8 - 2 * steps,  # step 2.5, but straight: S3
            0.9 + 0 * steps,  # never: neither enters, fallback S1
            0.5 - steps,  # step 2: tie, fallback S1
            0.9 + 0 * steps,  # never: ego first, S2
        ]
    )
    goals = [LEFT, LEFT, STRAIGHT, LEFT, LEFT, LEFT]
    batch = _episodes(make_batch, make_states, ego_y, opp_y, goals)
    ego_t, opp_t = conflict_entry_times(SCENARIO, batch)
    assert ego_t == pytest.approx([3, 1.5, 1.5, np.inf, 2, 1.5], abs=1e-9)
    assert opp_t == pytest.approx([2, 2, 2.5, np.inf, 2, np.inf], abs=1e-9)
    groups = intersection_groups(SCENARIO, batch, rule="box")
    np.testing.assert_array_equal(groups, ["S1", "S2", "S3", "S1", "S1", "S2"])
    with pytest.raises(ValueError, match="rule must be"):
        intersection_groups(SCENARIO, batch, rule="first")


def test_turns_left_by_prior_component():
    lw, r = SCENARIO.lane_width, SCENARIO.vehicle_radius
    goals = np.array(
        [
            [EGO_GOAL, (0.75 * lw, -0.25 * lw)],  # the left-turn mean
            [EGO_GOAL, (-0.25 * lw, -0.75 * lw)],  # the straight mean
            [EGO_GOAL, (lw, -r)],  # clamped to the box's east corner: left
            [EGO_GOAL, (-(lw / 2 - r), -lw)],  # the box's south-west corner: straight
        ]
    )
    np.testing.assert_array_equal(turns_left(SCENARIO, goals), [True, False, True, False])
