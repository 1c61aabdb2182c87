"""Argument checks that JAX's clamped indices and broadcasting cannot fool: params,
initial states and warm starts of the wrong shape, and contingency weights, hypotheses
and risk, are refused with a message naming the argument, for concrete arrays and under
`jax.jit` / `jax.vmap` (where only shapes are known; invalid traced values give
`RESULTS.invalid_input`).

The intersection cases run with the solve replaced by a failure: the errors come before
anything is solved or compiled. The under-jit cases use the toy line game (a 2-player LQ
game of horizon 4); only the value checks under jit compile a (toy) solve, once.
"""

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from _toy import ToyLine  # noqa: E402

import inverse_games.games._solve as solve_module  # noqa: E402
from inverse_games.games import (  # noqa: E402
    ContingencyGame,
    ContingencyParams,
    ParamSpec,
    TrajectoryGame,
    solve_game,
    solve_games,
)
from inverse_games.scenarios import Highway, Intersection  # noqa: E402
from inverse_games.solver import RESULTS  # noqa: E402

SCN = Intersection()
GAME = SCN.game()
X = SCN.approach_state()
GOALS = SCN.params(jnp.array([0.45, -0.15]))
CG = ContingencyGame(GAME, 2)
CX = CG.initial_state(X, 3)
HYPS = jnp.stack([GOALS, GOALS])

_TOY = ToyLine().game()
TOY = TrajectoryGame(players=_TOY.players, horizon=_TOY.horizon, param_spec=(2,))
TOY_X = jnp.array([0.1, 0.0, -0.2, 0.1])
TOY_P = jnp.array([1.0, -0.5])
TOY_CG = ContingencyGame(TOY, 2, shared_plan=True)
TOY_CX = TOY_CG.initial_state(TOY_X)
TOY_HYPS = jnp.array([[1.0, -0.5], [1.0, 0.5]])


@pytest.fixture
def no_solve(monkeypatch):
    """Any solve reached (let alone compiled) fails the test."""

    def fail(*args, **kwargs):
        raise AssertionError("a solve was reached")

    monkeypatch.setattr(solve_module, "solve_gnep", fail)
    monkeypatch.setattr(solve_module, "solve_gnep_batch", fail)


def test_scenarios_declare_their_param_shapes():
    assert GAME.param_spec == ParamSpec.like(jnp.zeros((2, 2)))
    assert Highway().game().param_spec == ParamSpec.like(jnp.zeros(2))
    assert _TOY.param_spec is None  # a game that declares none is not checked


# ---- concrete arrays, intersection: refused before any solve ------------------------------
@pytest.mark.parametrize("shape", [(2,), (3,), (8,), (2, 3), (1, 2, 2)])
def test_intersection_params_of_the_wrong_shape(no_solve, shape):
    expected = rf"solve_game: params has shape {_re(shape)}, expected \(2, 2\)"
    with pytest.raises(ValueError, match=expected):
        solve_game(GAME, X, np.zeros(shape))


def test_intersection_initial_state_and_warm_start_of_the_wrong_shape(no_solve):
    with pytest.raises(ValueError, match=r"initial_state has shape \(7,\), expected \(8,\)"):
        solve_game(GAME, X[:7], GOALS)
    n_z = GAME.mcp_size(X.dtype, GOALS)
    with pytest.raises(ValueError, match=rf"warm_start has shape \(5,\), expected \({n_z},\)"):
        solve_game(GAME, X, GOALS, warm_start=jnp.zeros(5))
    with pytest.raises(ValueError, match=rf"warm_start has shape \(2, {n_z}\)"):
        solve_game(GAME, X, GOALS, warm_start=jnp.zeros((2, n_z)))


def test_intersection_batches_of_the_wrong_shapes(no_solve):
    xs = jnp.stack([X, X])
    n_z = GAME.mcp_size(X.dtype, GOALS)
    with pytest.raises(ValueError, match=r"params has shape \(2, 3\), expected \(2, 2, 2\)"):
        solve_games(GAME, xs, jnp.zeros((2, 3)))
    with pytest.raises(ValueError, match=r"params leaf needs a leading batch axis of 2"):
        solve_games(GAME, xs, jnp.zeros((3, 2, 2)))
    with pytest.raises(ValueError, match=r"initial_states has shape \(2, 7\)"):
        solve_games(GAME, xs[:, :7], jnp.zeros((2, 2, 2)))
    ok = jnp.stack([GOALS, GOALS])
    with pytest.raises(ValueError, match=rf"warm_starts has shape \(3, {n_z}\), expected \(2,"):
        solve_games(GAME, xs, ok, warm_starts=jnp.zeros((3, n_z)))
    with pytest.raises(ValueError, match=rf"warm_starts has shape \(2, 5\), expected \(2, {n_z}\)"):
        solve_games(GAME, xs, ok, warm_starts=jnp.zeros((2, 5)))


@pytest.mark.parametrize(
    "cparams, message",
    [
        (ContingencyParams((1.5, -0.5), HYPS), r"params.weights must be non-negative"),
        (ContingencyParams((1, 1), HYPS), r"params.weights must sum to 1 .*\(sum 2.0\)"),
        (ContingencyParams((0.5, 0.5 + 1e-5), HYPS), r"params.weights must sum to 1"),
        (ContingencyParams((np.nan, 0.5), HYPS), r"params.weights contains NaN"),
        (
            ContingencyParams((0.5, 0.5), jnp.stack([GOALS] * 3)),
            r"params.params has shape \(3, 2, 2\), expected a leading axis of K = 2",
        ),
        (
            ContingencyParams((0.2, 0.3, 0.5), HYPS),
            r"params.weights has shape \(3,\), expected \(2,\)",
        ),
        (
            ContingencyParams((0.5, 0.5), jnp.zeros((2, 3))),
            r"params.params has shape \(2, 3\), expected \(2, 2, 2\)",
        ),
        (ContingencyParams((0.5, 0.5), HYPS, -1.0), r"params.risk must be finite and >= 0"),
        (ContingencyParams((0.5, 0.5), HYPS, np.inf), r"params.risk must be finite and >= 0"),
        (ContingencyParams((0.5, 0.5), HYPS, jnp.ones(2)), r"params.risk has shape \(2,\)"),
        (GOALS, r"params of a contingency game must be ContingencyParams"),
    ],
    ids=[
        "negative-weight",
        "weights-sum-2",
        "weights-sum-off",
        "nan-weight",
        "3-hypotheses-for-K-2",
        "3-weights-for-K-2",
        "hypothesis-shape",
        "negative-risk",
        "inf-risk",
        "risk-shape",
        "plain-params",
    ],
)
def test_contingency_params_are_checked(no_solve, cparams, message):
    with pytest.raises(ValueError, match=f"solve_game: {message}"):
        solve_game(CG.game, CX, cparams)


def test_contingency_batches_are_checked(no_solve):
    xs = jnp.stack([CX, CX])
    hyps = jnp.stack([HYPS, HYPS])
    with pytest.raises(ValueError, match=r"solve_games: params.weights has shape \(2, 3\)"):
        solve_games(CG.game, xs, ContingencyParams(jnp.full((2, 3), 1 / 3), hyps))
    three = jnp.stack([jnp.stack([GOALS] * 3)] * 2)
    with pytest.raises(ValueError, match=r"params.params has shape \(2, 3, 2, 2\), expected a"):
        solve_games(CG.game, xs, ContingencyParams(jnp.full((2, 2), 0.5), three))


def test_equal_weights_within_rounding_are_accepted(no_solve):
    # Valid arguments get past the checks (to the solve, here a failure).
    w = jnp.full(3, 1.0) / 3.0
    cg = ContingencyGame(GAME, 3)
    with pytest.raises(AssertionError, match="a solve was reached"):
        solve_game(cg.game, cg.initial_state(X, 2), ContingencyParams(w, jnp.stack([GOALS] * 3)))


def test_a_batch_flags_its_invalid_members_instead_of_raising():
    """Like NaN members, a member with invalid weights or risk is made NaN (the solver's
    `invalid_input`), so one bad member never spoils the batch; valid ones pass as is."""
    spec = CG.game.param_spec
    w = jnp.array([[0.3, 0.7], [1.5, -0.5], [1.0, 1.0], [0.5, 0.5]])
    risk = jnp.array([0.0, 0.0, 0.0, -1.0])
    out = spec.check(ContingencyParams(w, jnp.stack([HYPS] * 4), risk), "solve_games", batch=4)
    np.testing.assert_array_equal(out.weights[0], w[0])
    assert np.isnan(out.weights[1:]).all()
    good = ContingencyParams(w[:1], HYPS[None], risk[:1])
    assert spec.check(good, "solve_games", batch=1) is good


def test_pytree_specs_name_the_leaf():
    spec = ParamSpec.like({"goal": jnp.zeros(2), "weight": jax.ShapeDtypeStruct((), float)})
    spec.check({"goal": jnp.zeros(2), "weight": 1.0}, "solve_game")
    with pytest.raises(ValueError, match=r"solve_game: params\['goal'\] has shape \(3,\)"):
        spec.check({"goal": jnp.zeros(3), "weight": 1.0}, "solve_game")
    with pytest.raises(ValueError, match=r"params has the structure and shapes \{'goal'"):
        spec.check({"goal": jnp.zeros(2)}, "solve_game")
    with pytest.raises(ValueError, match=r"non-negative sizes"):
        TrajectoryGame(players=_TOY.players, horizon=4, param_spec=(2, -1))


# ---- under jax.jit / jax.vmap: shapes refused at trace time --------------------------------
def test_under_jit_params_initial_state_and_warm_start_shapes_are_refused(no_solve):
    solve = jax.jit(lambda x, p: solve_game(TOY, x, p))
    for shape in [(1,), (3,), (2, 2)]:
        with pytest.raises(ValueError, match=rf"params has shape {_re(shape)}, expected \(2,\)"):
            solve(TOY_X, jnp.zeros(shape))
    with pytest.raises(ValueError, match=r"initial_state has shape \(5,\), expected \(4,\)"):
        solve(jnp.zeros(5), TOY_P)
    with pytest.raises(ValueError, match=r"warm_start has shape \(3,\), expected \(8,\)"):
        jax.jit(lambda z: solve_game(TOY, TOY_X, TOY_P, warm_start=z))(jnp.zeros(3))
    with pytest.raises(ValueError, match=r"params has shape \(3,\), expected \(2,\)"):
        jax.vmap(lambda p: solve_game(TOY, TOY_X, p))(jnp.zeros((4, 3)))


def test_under_jit_batch_shapes_are_refused(no_solve):
    solve = jax.jit(lambda x, p, z: solve_games(TOY, x, p, warm_starts=z))
    xs, ps, zs = jnp.stack([TOY_X] * 2), jnp.stack([TOY_P] * 2), jnp.zeros((2, 8))
    with pytest.raises(ValueError, match=r"params has shape \(2, 3\), expected \(2, 2\)"):
        solve(xs, jnp.zeros((2, 3)), zs)
    with pytest.raises(ValueError, match=r"leading batch axis of 2, got shape \(3, 2\)"):
        solve(xs, jnp.zeros((3, 2)), zs)
    with pytest.raises(ValueError, match=r"warm_starts has shape \(3, 8\), expected \(2, n_z\)"):
        solve(xs, ps, jnp.zeros((3, 8)))
    with pytest.raises(ValueError, match=r"warm_starts has shape \(2, 7\), expected \(2, 8\)"):
        solve(xs, ps, jnp.zeros((2, 7)))


def test_under_jit_contingency_shapes_are_refused(no_solve):
    solve = jax.jit(lambda cp: solve_game(TOY_CG.game, TOY_CX, cp))
    with pytest.raises(ValueError, match=r"params.weights has shape \(3,\), expected \(2,\)"):
        solve(ContingencyParams(jnp.full(3, 1 / 3), TOY_HYPS))
    with pytest.raises(ValueError, match=r"params.params has shape \(3, 2\), expected a leading"):
        solve(ContingencyParams(jnp.full(2, 0.5), jnp.zeros((3, 2))))
    with pytest.raises(ValueError, match=r"params.params has shape \(2, 3\), expected \(2, 2\)"):
        solve(ContingencyParams(jnp.full(2, 0.5), jnp.zeros((2, 3))))
    with pytest.raises(ValueError, match=r"params.risk has shape \(2,\), expected \(\)"):
        solve(ContingencyParams(jnp.full(2, 0.5), TOY_HYPS, jnp.zeros(2)))


def test_under_jit_invalid_contingency_values_give_invalid_input():
    """Traced values are only known at run time: invalid weights or risk give the
    solver's `invalid_input` (one compilation for every case)."""
    solve = jax.jit(lambda w, r: solve_game(TOY_CG.game, TOY_CX, ContingencyParams(w, TOY_HYPS, r)))
    assert bool(solve(jnp.array([0.3, 0.7]), jnp.array(0.0)).converged)
    for w, r in [
        ([1.5, -0.5], 0.0),
        ([1.0, 1.0], 0.0),
        ([0.3, 0.7 + 1e-5], 0.0),
        ([0.3, 0.7], -1.0),
        ([0.3, 0.7], np.inf),
    ]:
        sol = solve(jnp.array(w), jnp.array(r))
        assert sol.mcp.result == RESULTS.invalid_input, (w, r)
        assert int(sol.iterations) == 0


def _re(shape) -> str:
    """A shape as a regular expression: `(2, 3)` -> `\\(2, 3\\)`."""
    return str(tuple(shape)).replace("(", r"\(").replace(")", r"\)")
