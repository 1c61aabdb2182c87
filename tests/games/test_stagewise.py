"""Stage-wise linearisation of trajectory games equals full autodiff of the KKT map."""

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from inverse_games import KKTStructure  # noqa: E402
from inverse_games.games import (  # noqa: E402
    DoubleIntegrator,
    FunctionDynamics,
    Player,
    StagewiseStructure,
    TrajectoryGame,
    Unicycle,
    solve_game,
)
from inverse_games.scenarios import Highway, Intersection  # noqa: E402


def _pendulum(x, u):
    # a 3-state, 1-control user model with trigonometric and product terms
    return jnp.stack([x[0] + 0.1 * jnp.sin(x[1]), x[1] + 0.1 * x[2] * u[0], x[2] + 0.1 * u[0]])


def _user_game() -> TrajectoryGame:
    """Three players of different sizes; costs couple states and controls of all of
    them; private constraints that see other players; a shared constraint."""

    def cost0(xs, us, p):
        return (
            jnp.sum((xs[0][:2] - p[0]) ** 2)
            + 0.1 * jnp.sum(us[0] ** 2)
            + jnp.exp(-jnp.sum((xs[0][:2] - xs[1][:2]) ** 2))
        )

    def cost1(xs, us, p):
        return (
            jnp.sum((xs[1][:2] - p[1]) ** 2)
            + 0.2 * us[1][0] * us[0][1]
            + 0.3 * jnp.sum(us[1] ** 2)
            + 0.1 * xs[2][0] * xs[1][1]
        )

    def cost2(xs, us, p):
        return (xs[2][0] - p[2, 0]) ** 2 + 0.5 * us[2][0] ** 2 + 0.1 * jnp.sin(xs[0][0] * us[2][0])

    def cons0(xs, us, p):
        return jnp.stack([1.0 - xs[0][0] ** 2 - 0.5 * xs[0][1] ** 2, xs[0][0] - xs[1][0] + 2.0])

    def shared(xs, us, p):
        return jnp.stack([jnp.sum((xs[0][:2] - xs[1][:2]) ** 2) - 0.05 + 0.0 * us[2][0]])

    players = (
        Player(Unicycle(dt=0.2), cost0, cons0, state_bounds=((-5, -5, -1, -5), (5, 5, 1, 5))),
        Player(DoubleIntegrator(dt=0.2, dim=2), cost1, control_bounds=(-1.0, 1.0)),
        Player(
            FunctionDynamics(_pendulum, state_dim=3, control_dim=1),
            cost2,
            lambda xs, us, p: jnp.stack([2.0 - xs[2][2]]),
        ),
    )
    return TrajectoryGame(players=players, horizon=4, shared_constraints=shared)


def _check(game, x0, params, seed):
    stagewise = game.gnep(params)
    generic = game.gnep(params, stagewise=False)
    assert isinstance(stagewise.structure, StagewiseStructure)
    rng = np.random.default_rng(seed)
    z = jnp.asarray(
        np.concatenate(
            [0.3 * rng.normal(size=stagewise.n), rng.uniform(0.0, 2.0, size=stagewise.m)]
        )
    )
    args = (x0, params)

    # jitted: eager op-by-op dispatch through scans is far slower than compiling once
    @jax.jit
    def compute(z, args, alpha, beta, b):
        fast = stagewise.structure.linearise(stagewise.kkt, z, args)
        ref = generic.structure.linearise(generic.kkt, z, args)
        full = jax.jacfwd(generic.kkt)(z, args)  # independent: plain forward mode
        op = stagewise.structure.operator(fast, alpha, beta)
        dense = jnp.diag(alpha) + beta[:, None] * full
        return fast, ref, full, op.refined_solve(b, 2), jnp.linalg.solve(dense, b)

    alpha = jnp.asarray(rng.uniform(0.1, 1.0, size=z.shape[0]))
    beta = jnp.asarray(rng.uniform(0.1, 1.0, size=z.shape[0]))
    b = jnp.asarray(rng.normal(size=z.shape[0]))
    fast, ref, full, x_fast, x_dense = compute(z, args, alpha, beta, b)
    n = stagewise.n
    scale = max(float(jnp.max(jnp.abs(full[:n, :n]))), 1.0)
    np.testing.assert_allclose(fast.jxx, full[:n, :n], atol=1e-11 * scale)
    np.testing.assert_allclose(fast.g, full[n:, :n], atol=1e-11)
    np.testing.assert_allclose(fast.jxx, ref.jxx, atol=1e-11 * scale)
    # the eliminated operator (player blocks) solves like a plain dense solve
    np.testing.assert_allclose(x_fast, x_dense, rtol=1e-8, atol=1e-10)


def test_intersection_matches_autodiff():
    cfg = Intersection()
    _check(cfg.game(), cfg.approach_state(), cfg.params(jnp.array([0.4, -0.2])), seed=0)


def test_highway_matches_autodiff():
    cfg = Highway()
    x0, params = cfg.sample_episode(key=jax.random.PRNGKey(3))
    _check(cfg.game(), x0, params, seed=1)


def test_user_game_matches_autodiff():
    game = _user_game()
    x0 = jnp.array([0.1, 0.2, 0.3, 0.4, 1.0, -0.5, 0.2, 0.1, 0.3, -0.2, 0.5])
    params = jnp.array([[1.0, 1.0], [-1.0, 0.5], [0.4, 0.0]])
    _check(game, x0, params, seed=2)


def test_user_game_solves_to_same_equilibrium_both_ways():
    game = _user_game()
    x0 = jnp.array([0.1, 0.2, 0.3, 0.4, 1.0, -0.5, 0.2, 0.1, 0.3, -0.2, 0.5])
    params = jnp.array([[1.0, 1.0], [-1.0, 0.5], [0.4, 0.0]])
    sol = solve_game(game, x0, params)
    assert bool(sol.converged)
    # the generic linearisation, from the stage-wise solution: already a solution
    generic = game.gnep(params, stagewise=False)
    f = generic.kkt(sol.mcp.z, (x0, params))
    lower, upper = generic.mcp_bounds()
    nat = sol.mcp.z - jnp.clip(sol.mcp.z - f, lower, upper)
    assert float(jnp.max(jnp.abs(nat))) <= 1e-8
    assert not isinstance(generic.structure, StagewiseStructure)
    assert isinstance(generic.structure, KKTStructure)
