"""B-PinE's equilibrium selection by the others' observed motion (`equilibria="observed"`):
its selection rule against hand-made candidates on the toy game (that with a unique
equilibrium it changes nothing is in test_belief_planners.py, beside the tracked run)."""

import jax

jax.config.update("jax_enable_x64", True)

import equinox as eqx  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from test_belief_planners import SETTINGS, TOY, TOY_PARAMS, TOY_X0, blobs  # noqa: E402

from inverse_games.planning import BPinE  # noqa: E402
from inverse_games.planning._equilibria import braking_start, select  # noqa: E402
from inverse_games.simulation import History, simulate  # noqa: E402


def test_braking_start_holds_the_scenarios_braking_controls():
    """The ego's block of the start is `scenario.brake` rolled out (the toy coasts: zero
    controls by the base class's default), the rest zero."""
    z = braking_start(TOY, 40, jnp.array([0.1, 0.3, 0.0, 0.0]), jnp.float64)
    assert z.shape == (40,) and not np.any(np.asarray(z))


@pytest.fixture(scope="module")
def candidates():
    """A tracked solution at step 3 of a toy episode, and the history it came from."""
    planner = BPinE(TOY, blobs(), SETTINGS, equilibria="observed")
    played = simulate(TOY, TOY_X0, TOY_PARAMS, steps=4)  # the true game's play
    keys = jax.random.split(jax.random.PRNGKey(0), 3)
    carry = planner.init(TOY, TOY_X0, TOY_PARAMS, key=keys)
    t = 3
    history = History(states=played.states, t=jnp.asarray(t, jnp.int32))
    for s in range(t + 1):
        _, carry = planner.plan(
            carry, History(states=played.states, t=jnp.asarray(s, jnp.int32)), key=keys[0]
        )
    weights = jnp.full((3, 2), 0.5)
    cparams = planner._params(carry.known, carry.hypotheses, weights)
    sol, _ = BPinE(TOY, blobs(), SETTINGS, equilibria="tracked").solve(carry, history, cparams)
    return planner, sol, weights, played.states[:, t - 1], played.states[:, t]


def _nudged(sol, by):
    """The solution with every opponent's predicted next position moved by `by`."""
    states = sol.trajectory.states
    moved = tuple(s if i == 0 else s.at[:, 1, 0].add(by) for i, s in enumerate(states))
    return eqx.tree_at(lambda s: s.trajectory.states, sol, moved)


def test_the_candidate_fitting_the_observed_motion_is_executed(candidates):
    planner, sol, weights, prev, now = candidates
    off = _nudged(sol, 2.0)  # far beyond the toy's motion per step (dt = 0.5)
    seen = jnp.asarray(True)
    for a, b, took_b in ((sol, off, False), (off, sol, True)):
        executed, other, take_b, restart = select(planner, a, b, weights, prev, now, seen)
        assert np.all(np.asarray(take_b) == took_b)
        np.testing.assert_array_equal(executed.trajectory.states[1], sol.trajectory.states[1])
        np.testing.assert_array_equal(other.trajectory.states[1], off.trajectory.states[1])
        # The same ego controls in both: the chains merged, the alternative restarts.
        assert np.all(np.asarray(restart))
    # Before two states are seen, the tracked chain is kept.
    _, _, take_b, _ = select(planner, off, sol, weights, prev, now, jnp.asarray(False))
    assert not np.any(np.asarray(take_b))


def test_bad_equilibria_setting_is_refused():
    with pytest.raises(ValueError, match="equilibria must be 'tracked' or 'observed'"):
        BPinE(TOY, blobs(), SETTINGS, equilibria="best")


def test_braking_start_fills_every_branch_of_a_branched_ego():
    """With branching before the horizon the ego has one control per branch and step:
    every copy holds the braking controls, the first of them the scenario's brake."""
    from inverse_games.planning._equilibria import alternative_starts
    from inverse_games.scenarios import Intersection

    scenario = Intersection()
    planner = BPinE(scenario, blobs(), SETTINGS, branching_time=5)
    d0, T = scenario.game().control_dims[0], scenario.horizon
    width = planner.assembled.control_dims[0]
    assert width == 2 * d0
    x0, _ = scenario.sample_episode(key=jax.random.PRNGKey(0))
    n_z = T * width + 7
    z = alternative_starts(planner, jnp.ones((1, n_z)), jnp.array([True]), x0[None])
    ego = np.asarray(z[0, : T * width]).reshape(T, width)
    np.testing.assert_array_equal(ego[:, :d0], ego[:, d0:])
    np.testing.assert_allclose(ego[0, :d0], np.asarray(scenario.brake(x0))[:d0])
    assert not np.any(np.asarray(z[0, T * width :]))  # the rest zero
    # Where the chain does not restart, its own warm start is kept.
    kept = alternative_starts(planner, jnp.ones((1, n_z)), jnp.array([False]), x0[None])
    np.testing.assert_array_equal(kept, 1.0)
