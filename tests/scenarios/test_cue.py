"""The intersection's visual-cue option: the prior it implies, its sampling, and stored
entries written before the option existed."""

import jax
import numpy as np
import pytest

from inverse_games.data import same_scenario, scenario_config, scenario_from_config
from inverse_games.scenarios import Intersection


def test_type_cue_sets_the_intent_weights_and_the_draws_follow_them():
    scenario = Intersection(cue="type")
    assert scenario.goal_prior.weights == (0.4, 0.6)
    assert Intersection(cue="colour").goal_prior.weights == (0.5, 0.5)
    keys = jax.random.split(jax.random.PRNGKey(0), 4000)
    _, params = scenario.sample_episodes(keys)
    goals = np.asarray(params)[:, 1]
    left = np.mean(goals[:, 0] > 0.15)  # left-turn goals lie east, x about 0.45
    assert abs(left - 0.4) < 3 * np.sqrt(0.24 / 4000)
    # Without a cue the draws are those of the scenario as it always was.
    _, plain = Intersection().sample_episodes(keys[:5])
    _, colour = Intersection(cue="colour").sample_episodes(keys[:5])
    np.testing.assert_array_equal(np.asarray(plain), np.asarray(colour))
    with pytest.raises(ValueError, match="cue must be one of"):
        Intersection(cue="signal")


def test_entries_from_before_the_cue_name_the_same_scenario():
    entry = scenario_config(Intersection())
    assert entry["config"]["cue"] == "none"
    old = {
        "name": "intersection",
        "config": {k: v for k, v in entry["config"].items() if k != "cue"},
    }
    assert same_scenario(old, entry) and not same_scenario(
        old, scenario_config(Intersection(cue="type"))
    )
    assert scenario_from_config(scenario_config(Intersection(cue="type"))).cue == "type"
