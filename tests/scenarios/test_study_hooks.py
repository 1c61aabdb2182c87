"""The scenarios' study hooks: `Intersection` measures and groups its trials as the
study always did (`IntersectionAdapter`, `intersection_groups`), and the highway's
defaults take each car's position from its `(p, v)` block."""

import numpy as np

from inverse_games.evaluation import IntersectionAdapter, intersection_groups
from inverse_games.scenarios import Highway, Intersection


def test_intersection_hooks_are_the_papers_rules(make_batch, make_states):
    scenario = Intersection()
    rng = np.random.default_rng(0)
    states = rng.normal(size=(3, 5, 8))
    controls = rng.normal(size=(3, 4, 4))
    by_hand = IntersectionAdapter(scenario)
    for mine, theirs in zip(
        scenario.agent_positions(states), by_hand.positions(states), strict=True
    ):
        np.testing.assert_array_equal(mine, theirs)
    np.testing.assert_array_equal(scenario.ego_steering(controls), controls[..., 1])
    # Groups: the same motion with a left-turn and a straight-on goal (S3).
    t = np.arange(30)[:, None]
    ego = np.concatenate([np.full((30, 1), 0.15), -0.6 + 0.04 * t], -1)
    opp = np.concatenate([np.full((30, 1), -0.08), 0.6 - 0.04 * t], -1)
    goals = np.stack([scenario.params(scenario.goal_prior.means[k]) for k in (0, 1)])
    batch = make_batch(
        make_states(np.stack([ego] * 2), np.stack([opp] * 2)), controls[:2, :1].repeat(29, 1), goals
    )
    groups = scenario.trial_groups(batch)
    np.testing.assert_array_equal(groups, intersection_groups(scenario, batch))
    assert groups[1] == "S3" and groups[0] in ("S1", "S2")
    assert scenario.view == "road" and Highway.view == "lane"


def test_highway_defaults_are_the_cars_positions():
    highway = Highway()
    states = np.array([[[12.0, 5.0, 3.0, 6.0]]])
    front, rear = highway.agent_positions(states)
    assert front.tolist() == [[[12.0]]] and rear.tolist() == [[[3.0]]]
