"""The exact-belief planner's filter against an independent grid posterior on the toy
game, and its grid of the prior."""

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from _toy import ToyLine  # noqa: E402

from inverse_games.games import solve_game  # noqa: E402
from inverse_games.planning import BeliefSettings, ExactBPinE, GridBelief  # noqa: E402
from inverse_games.planning._exact import _filter_update  # noqa: E402
from inverse_games.scenarios import GoalMixture  # noqa: E402
from inverse_games.simulation import simulate  # noqa: E402

TOY = ToyLine()


def test_grid_holds_the_prior_mass_of_each_component():
    grid = GridBelief.from_mixture(TOY.hidden_prior, size=40, span=3.0)
    w = np.exp(np.asarray(grid.log_prior))
    pts = np.asarray(grid.points)[:, 0]
    assert grid.size == 80 and np.isclose(w.sum(), 1.0)
    # Each component's half of the grid carries its weight, and its mean and spread (up
    # to the other component's tail at the inner edge, 3.7 of its stds away: a shift of
    # 5e-5 in the mean): the
    # midpoint rule at 0.15 std per cell on +-3 std, where a Gaussian cut at 3 std has
    # the standard deviation sqrt(1 - 6 phi(3) / (2 Phi(3) - 1)) = 0.98658 of its own.
    for c, (mean, std) in enumerate(((-0.5, 0.15), (0.5, 0.15))):
        part = slice(40 * c, 40 * (c + 1))
        m = w[part].sum()
        assert abs(m - 0.5) < 1e-6
        mu = np.sum(w[part] * pts[part]) / m
        sd = np.sqrt(np.sum(w[part] * (pts[part] - mu) ** 2) / m)
        assert abs(mu - mean) < 2e-4 and abs(sd - 0.98658 * std) < 2e-3 * std
    # Samples lie inside the cells, by their weights.
    s = np.asarray(grid.sample(grid.log_prior, 20_000, key=jax.random.PRNGKey(0)))[:, 0]
    assert abs(np.mean(s > 0) - 0.5) < 0.02 and np.all(np.abs(s) <= 0.5 + 3 * 0.15 + 1e-12)
    mixture = GoalMixture((0.5, 0.5), ((0.0,), (0.3,)), ((0.1,), (0.1,)), ("a", "b"), ((-1,), (1,)))
    with pytest.raises(ValueError, match="overlap"):
        GridBelief.from_mixture(mixture)


def test_filter_is_the_prior_times_every_steps_likelihood():
    """The filter's log weights after a played episode equal the prior times the product
    over steps of N(observed opponent state; its predicted one, noise^2), computed here
    point by point with single solves from the recorded states; and the posterior
    concentrates on the true goal."""
    x0 = jnp.array([[0.05, 0.0, 0.0, 0.0]])
    truth = 0.62
    params = jnp.array([[1.0, truth]])
    played = simulate(TOY, x0, params, steps=TOY.episode_steps)
    states = np.asarray(played.states[0])
    grid = GridBelief.from_mixture(TOY.hidden_prior, size=8, span=3.0)
    planner = ExactBPinE(TOY, None, BeliefSettings(samples=50), grid=grid, noise=0.02)
    carry = planner.init(TOY, x0, params, key=jax.random.split(jax.random.PRNGKey(0), 1))
    game = TOY.game()
    reference = np.asarray(grid.log_prior).copy()
    for t in range(1, len(states)):
        log_w, warm = _filter_update(
            planner, carry, jnp.asarray(states[None, t - 1]), jnp.asarray(states[None, t])
        )
        carry = type(carry)(carry.belief, log_w, warm)
        for g, theta in enumerate(np.asarray(grid.points)):
            sol = solve_game(game, jnp.asarray(states[t - 1]), TOY.with_hidden(params[0], theta))
            opponent = np.asarray(sol.states[1][1])  # its state after the first control
            seen = states[t][2:]
            reference[g] += -0.5 * np.sum(((seen - opponent) / 0.02) ** 2)
    reference -= np.logaddexp.reduce(reference)
    got = np.asarray(carry.log_weights[0])
    top = reference > reference.max() - 30  # where the weights are not negligible
    assert np.allclose(got[top], reference[top], atol=1e-6)
    # The points the filter dropped (`prune_nats`, 25) are negligible in the reference too.
    dropped = np.isneginf(got)
    assert dropped.any() and np.all(reference[dropped] < reference.max() - 25)
    w = np.exp(got)
    mean = np.sum(w * np.asarray(grid.points)[:, 0])
    assert abs(mean - truth) < 0.05 and w[np.asarray(grid.points)[:, 0] < 0].sum() < 1e-6


def test_bad_exact_settings_are_refused():
    grid = GridBelief.from_mixture(TOY.hidden_prior, size=4, span=3.0)
    with pytest.raises(ValueError, match="prune_nats must be positive, got 0"):
        ExactBPinE(TOY, None, BeliefSettings(samples=50), grid=grid, prune_nats=0.0)
    with pytest.raises(ValueError, match="noise must be positive"):
        ExactBPinE(TOY, None, BeliefSettings(samples=50), grid=grid, noise=-1.0)
