"""Messages a user meets when calling the game solve: params given as Python lists,
tuples or numpy arrays are used as arrays, and params of the wrong shape name the cost or
constraint that failed and the shapes, instead of an error from inside a JAX trace.

A small game (the README's chase game, horizon 5) keeps compilation short; the error
paths fail at trace time and compile nothing."""

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import inverse_games.games as g  # noqa: E402
from inverse_games.scenarios import Intersection  # noqa: E402

GOAL = [1.0, -1.0]
X0 = jnp.array([0.0, 0, 0, 0, 1, 1, 0, 0])


def cost(states, controls, goal):
    (p0, _), (u0, _) = states, controls
    return jnp.sum((p0[:2] - goal) ** 2) + 0.1 * jnp.sum(u0**2)


def chase(states, controls, goal):
    (p0, p1), (_, u1) = states, controls
    return jnp.sum((p1[:2] - p0[:2]) ** 2) + 0.1 * jnp.sum(u1**2)


def keep_off_goal(states, controls, goal):  # player 1 stays 0.1 away from the goal
    return jnp.sum((states[1][:2] - goal) ** 2)[None] - 0.01


def game(constraints=None):
    dyn = g.DoubleIntegrator(dt=0.1, dim=2)
    return g.TrajectoryGame(
        players=(
            g.Player(dyn, cost, control_bounds=(-1.0, 1.0)),
            g.Player(dyn, chase, constraints=constraints),
        ),
        horizon=5,
    )


@pytest.fixture(scope="module")
def reference():
    return g.solve_game(game(), X0, jnp.array(GOAL))


@pytest.mark.parametrize(
    "goal",
    [GOAL, tuple(GOAL), np.array(GOAL), [1, -1]],
    ids=["list", "tuple", "numpy", "list-of-ints"],
)
def test_array_like_params_solve_like_arrays(reference, goal):
    sol = g.solve_game(game(), X0, goal)
    assert bool(sol.converged)
    for a, b in zip(sol.states, reference.states, strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_params_conversion_keeps_the_pytree_structure():
    from inverse_games.games._params import as_param_arrays

    out = as_param_arrays({"goals": [[0.15, 0.5], [0.1, -0.2]], "weight": 0.5, "n": 3})
    assert out["goals"].shape == (2, 2) and out["goals"].dtype == jnp.float64
    assert out["weight"].shape == () and out["n"] == 3  # ints stay as they are
    with pytest.raises(ValueError, match=r"solve_game: params entry \[\[1\.0\], \[1\.0, 2\.0\]\]"):
        as_param_arrays([[1.0], [1.0, 2.0]])


def test_wrong_goal_shape_names_the_players_cost_and_the_shapes():
    with pytest.raises(ValueError) as info:
        g.solve_game(game(), X0, [1.0, -1.0, 0.0])
    message = str(info.value)
    assert message.startswith("TrajectoryGame: player 0's stage cost failed on"), message
    assert "params of shape (3,)" in message and "states ((4,), (4,))" in message
    assert "\n" not in message
    assert info.value.__cause__ is not None  # the original error is chained


def test_wrong_goal_shape_in_a_constraint_names_it():
    with pytest.raises(ValueError, match=r"player 1's stage constraints failed .* shape \(3,\)"):
        g.solve_game(game(keep_off_goal), X0, np.zeros(3))


def test_batched_solve_converts_and_checks_params_too():
    # A list of per-instance goals is one (B, 3) array (not 6 separate numbers); each
    # instance's (3,) goal is then the wrong shape for the cost.
    with pytest.raises(ValueError, match=r"player 0's stage cost failed .* shape \(3,\)"):
        g.solve_games(game(), jnp.stack([X0, X0]), [[1.0, -1.0, 0.0]] * 2)
    with pytest.raises(ValueError, match="leading batch axis of 2, got shape \\(3,\\)"):
        g.solve_games(game(), jnp.stack([X0, X0]), [1.0, -1.0, 0.0])


def test_intersection_params_of_the_wrong_shape():
    # The intersection declares its params' shape: the declared one is named (games that
    # declare none get the stage function's failure above).
    scn = Intersection()
    x0, _ = scn.sample_episode(key=jax.random.PRNGKey(0))
    with pytest.raises(
        ValueError, match=r"solve_game: params has shape \(2, 3\), expected \(2, 2\)"
    ):
        g.solve_game(scn.game(), x0, [[0.15, 0.5, 0.0], [0.1, -0.2, 0.0]])
