"""Contingency games on the intersection: the limits that define them (identical
hypotheses = the ordinary game; branching at time 0 = one ordinary game per hypothesis),
shared controls up to the branching time, the ego's plan against an independent SLSQP
minimisation of its weighted branch costs, implicit gradients against finite
differences, batching, and K = 3 on a linear-quadratic game.

Compiling the assembled intersection game costs about 10 s: every test reuses the
module-level jitted solve.
"""

import math

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from _toy import ToyLine  # noqa: E402
from scipy.optimize import minimize  # noqa: E402

from inverse_games.games import (  # noqa: E402
    ContingencyGame,
    ContingencyParams,
    solve_game,
    solve_games,
)
from inverse_games.games._branches import _reads_only_player0  # noqa: E402
from inverse_games.scenarios import Intersection  # noqa: E402
from inverse_games.solver import SemismoothNewton  # noqa: E402

TIGHT = SemismoothNewton(atol=1e-11)
SCN = Intersection()
BASE = SCN.game()
CG = ContingencyGame(BASE, 2)
GAME = CG.game
T = SCN.horizon
# Both cars at full speed, close enough to the crossing that the ego's equilibrium plan
# depends on the opponent's intent (left turn vs straight).
X = jnp.array([0.15, -0.3, 0.2, math.pi / 2, -0.08, 0.3, 0.2, -math.pi / 2])
LEFT = SCN.params(jnp.array([0.45, -0.15]))
STRAIGHT = SCN.params(jnp.array([-0.15, -0.45]))
WEIGHTS = jnp.array([0.3, 0.7])

solve = jax.jit(lambda x, p: solve_game(GAME, x, p, solver=TIGHT))
solve_base = jax.jit(lambda x, p: solve_game(BASE, x, p, solver=TIGHT))


def contingency(tb, hyps, weights=WEIGHTS):
    cp = ContingencyParams(weights=weights, params=jnp.stack(hyps))
    sol = solve(CG.initial_state(X, tb), cp)
    assert bool(sol.converged), f"t_b={tb}: residual {float(sol.residual):.2e}"
    return sol, CG.branches(sol.trajectory)


@pytest.fixture(scope="module")
def ordinary():
    out = {}
    for name, p in (("left", LEFT), ("straight", STRAIGHT)):
        sol = solve_base(X, p)
        assert bool(sol.converged)
        out[name] = sol
    # The state is an interactive one: the ego's plan depends on the intent.
    gap = np.abs(np.asarray(out["left"].controls[0] - out["straight"].controls[0])).max()
    assert gap > 0.05
    return out


def _assert_branch_is(branches, k, sol, atol=1e-7):
    for i in range(2):
        np.testing.assert_allclose(branches.states[i][k], sol.states[i], rtol=0, atol=atol)
        np.testing.assert_allclose(branches.controls[i][k], sol.controls[i], rtol=0, atol=atol)


def test_identical_hypotheses_give_the_ordinary_game(ordinary):
    _, br = contingency(5, (LEFT, LEFT))
    _assert_branch_is(br, 0, ordinary["left"])
    _assert_branch_is(br, 1, ordinary["left"])


def test_branching_at_zero_gives_each_hypothesis_its_own_game(ordinary):
    _, br = contingency(0, (LEFT, STRAIGHT))
    _assert_branch_is(br, 0, ordinary["left"])
    _assert_branch_is(br, 1, ordinary["straight"])


@pytest.mark.parametrize("tb", [7, T])
def test_ego_branches_share_controls_until_the_branching_time(tb, ordinary):
    _, br = contingency(tb, (LEFT, STRAIGHT))
    u = np.asarray(br.controls[0])
    np.testing.assert_array_equal(u[0, :tb], u[1, :tb])
    if tb < T:
        assert np.abs(u[0, tb:] - u[1, tb:]).max() > 1e-3  # then they do branch
    # A hedged plan: neither hypothesis' own equilibrium plan.
    for name in ("left", "straight"):
        assert np.abs(u[0] - np.asarray(ordinary[name].controls[0])).max() > 1e-3


def test_shared_plan_game_equals_branching_at_the_horizon():
    """The single-plan assembly (one ego copy, no countdown) is the same game as
    branching at T."""
    shared = ContingencyGame(BASE, 2, shared_plan=True)
    cp = ContingencyParams(weights=WEIGHTS, params=jnp.stack((LEFT, STRAIGHT)))
    sol = jax.jit(lambda x, p: solve_game(shared.game, x, p, solver=TIGHT))(
        shared.initial_state(X), cp
    )
    assert bool(sol.converged)
    assert shared.game.n_controls == 3 * T * 2  # 90 unknowns instead of 120
    _, ref = contingency(T, (LEFT, STRAIGHT))
    got = shared.branches(sol.trajectory)
    for i in range(2):
        np.testing.assert_allclose(got.states[i], ref.states[i], rtol=0, atol=1e-8)
        np.testing.assert_allclose(got.controls[i], ref.controls[i], rtol=0, atol=1e-8)
    with pytest.raises(ValueError, match="no branching time"):
        shared.initial_state(X, 3)


def _ego_weighted_cost_and_rows(tb, hyps, weights, opponent_controls):
    """The ego's problem written directly with the *base* game: decision = shared
    controls for t < t_b and one control sequence per branch after; cost = weighted sum
    of the base game's ego cost in each branch, opponents' controls fixed; rows = the
    base game's ego rows in each branch."""
    gnep = BASE.gnep(LEFT)
    owner = np.asarray(gnep.constraint_owner)
    n_ego = T * 2

    def unpack(v):
        shared = v[: tb * 2].reshape(tb, 2)
        own = v[tb * 2 :].reshape(2, T - tb, 2)
        return [jnp.concatenate([shared, own[k]]).reshape(-1) for k in range(2)]

    def evaluate(v):
        costs, rows = [], []
        for k, u0 in enumerate(unpack(v)):
            u = jnp.concatenate([u0, opponent_controls[k].reshape(-1)])
            c, g = gnep.fn(u, (X, hyps[k]))
            costs.append(weights[k] * c[0])
            rows.append(g[owner == 0])
        return sum(costs), jnp.concatenate(rows)

    cost = jax.jit(lambda v: evaluate(v)[0])
    rows = jax.jit(lambda v: evaluate(v)[1])
    return cost, jax.jit(jax.grad(cost)), rows, jax.jit(jax.jacfwd(rows)), n_ego, unpack


def test_ego_plan_minimises_its_weighted_branch_costs():
    tb, hyps = 7, (LEFT, STRAIGHT)
    _, br = contingency(tb, hyps)
    opp = np.asarray(br.controls[1])
    cost, grad, rows, jac, _, _ = _ego_weighted_cost_and_rows(tb, hyps, WEIGHTS, opp)
    u = np.asarray(br.controls[0])
    v_star = np.concatenate([u[0, :tb].reshape(-1), u[:, tb:].reshape(-1)])
    lo, hi = -np.tile([SCN.max_acceleration, SCN.max_steering], len(v_star) // 2), None
    hi = -lo
    assert float(rows(v_star).min()) >= -1e-9
    best = float(cost(v_star))
    rng = np.random.default_rng(0)
    for start in (v_star, np.clip(v_star + 0.02 * rng.standard_normal(v_star.shape), lo, hi)):
        res = minimize(
            lambda v: (float(cost(v)), np.asarray(grad(v))),
            start,
            jac=True,
            method="SLSQP",
            bounds=list(zip(lo, hi, strict=True)),
            constraints=[dict(type="ineq", fun=lambda v: np.asarray(rows(v)), jac=jac)],
            options=dict(maxiter=500, ftol=1e-14),
        )
        assert float(rows(res.x).min()) >= -1e-7
        assert res.fun >= best - 1e-8, f"a profitable deviation: {res.fun:.10f} < {best:.10f}"


def test_batched_solve_equals_single_solves():
    hyps = jnp.stack([jnp.stack([LEFT, STRAIGHT]), jnp.stack([STRAIGHT, STRAIGHT])])
    cp = ContingencyParams(weights=jnp.stack([WEIGHTS, WEIGHTS[::-1]]), params=hyps)
    x0 = jnp.stack([CG.initial_state(X, 7), CG.initial_state(X, 3)])
    batch = solve_games(GAME, x0, cp, solver=TIGHT, accept=CG.accept(SCN.admissible))
    for i in range(2):
        one = solve(x0[i], jax.tree_util.tree_map(lambda a, i=i: a[i], cp))
        np.testing.assert_allclose(batch.mcp.z[i], one.mcp.z, rtol=0, atol=1e-7)


def test_own_state_rows_are_detected_from_the_jaxpr():
    b = CG._branches
    dtype = jnp.float64
    xs = (jnp.zeros(2 * 4 + 1, dtype),) + tuple(jnp.zeros(4, dtype) for _ in range(2))
    us = (jnp.zeros(4, dtype), jnp.zeros(2, dtype), jnp.zeros(2, dtype))
    lane = BASE.players[0].constraints
    assert _reads_only_player0(lane, xs, us, LEFT, b)
    assert not _reads_only_player0(lambda s, u, p: s[1][:1] - s[0][:1], xs, us, LEFT, b)
    assert not _reads_only_player0(lambda s, u, p: s[0][:1] - p[0, :1], xs, us, LEFT, b)


TOY = ToyLine()
TOY_BASE = TOY.game()
TOY_X = jnp.array([0.1, 0.0, -0.2, 0.1])
TOY_GOALS = jnp.stack([jnp.array([1.0, g]) for g in (-0.8, 0.1, 0.7)])
TOY_W = jnp.array([0.2, 0.5, 0.3])


def test_three_hypotheses_on_a_linear_quadratic_game():
    cg = ContingencyGame(TOY_BASE, 3)
    cp = ContingencyParams(weights=TOY_W, params=TOY_GOALS)
    solve_toy = jax.jit(lambda x, p: solve_game(cg.game, x, p))
    base = jax.jit(jax.vmap(lambda g: solve_game(TOY_BASE, TOY_X, g)))(TOY_GOALS)
    indep = cg.branches(solve_toy(cg.initial_state(TOY_X, 0), cp).trajectory)
    for i in range(2):
        np.testing.assert_allclose(indep.states[i], base.states[i], atol=1e-8)
        np.testing.assert_allclose(indep.controls[i], base.controls[i], atol=1e-8)
    # Fully shared (t_b = T): one ego plan for all three; at an equilibrium of an
    # unconstrained game it is a stationary point of the weighted sum of its branch costs
    # (written with the base game), the opponents' branch controls fixed.
    br = cg.branches(solve_toy(cg.initial_state(TOY_X, TOY.horizon), cp).trajectory)
    u = np.asarray(br.controls[0])
    np.testing.assert_array_equal(u[0], u[1])
    np.testing.assert_array_equal(u[0], u[2])
    gnep = TOY_BASE.gnep(TOY_GOALS[0])

    def weighted(u0, opp):
        costs = jax.vmap(
            lambda o, g: gnep.fn(jnp.concatenate([u0, o.reshape(-1)]), (TOY_X, g))[0][0]
        )(opp, TOY_GOALS)
        return jnp.sum(TOY_W * costs)

    g = jax.jit(jax.grad(weighted))(jnp.asarray(u[0].reshape(-1)), br.controls[1])
    assert np.abs(np.asarray(br.controls[0][0] - base.controls[0][0])).max() > 1e-3
    np.testing.assert_allclose(np.asarray(g), 0.0, atol=1e-9)


def _toy_risk_plan(risk):
    cg = ContingencyGame(TOY_BASE, 3, shared_plan=True)
    cp = ContingencyParams(weights=TOY_W, params=TOY_GOALS, risk=risk)
    sol = solve_game(cg.game, cg.initial_state(TOY_X), cp, solver=TIGHT)
    assert bool(sol.converged)
    return cg.branches(sol.trajectory)


def _entropic_ego_cost(u0, opp_positions, lam):
    """The ego's risk-sensitive cost written out: its 1-D double-integrator rollout, the
    toy's stage costs against each branch's opponent positions `(K, T)`, and
    `sum_t (1 / lam) log sum_k w_k exp(lam c_k,t)` (`scipy`-free, closed form)."""
    dt, cw, coupling = TOY.dt, TOY.control_weight, TOY.coupling
    p, v, positions = TOY_X[0], TOY_X[1], []
    for a in u0:
        p, v = p + v * dt + 0.5 * a * dt**2, v + a * dt
        positions.append(p)
    p = jnp.stack(positions)  # (T,): ego positions at t = 1..T
    ego_goal = TOY_GOALS[0, 0]
    c = (p - ego_goal) ** 2 + cw * u0**2 + coupling * (p - opp_positions) ** 2  # (K, T)
    return jnp.sum(jnp.log(jnp.sum(TOY_W[:, None] * jnp.exp(lam * c), axis=0)) / lam)


def test_risk_averse_ego_minimises_its_entropic_risk():
    """With risk `lambda`, the shared ego plan is a stationary point of the stage-wise
    entropic risk of its branch costs (the opponents' branch plans fixed), differs from
    the expected-cost plan, and tends to it as `lambda -> 0`; risk 0 is the expected
    cost exactly."""
    expected = _toy_risk_plan(None)
    np.testing.assert_array_equal(
        _toy_risk_plan(jnp.asarray(0.0)).controls[0], expected.controls[0]
    )
    lam = 5.0
    br = _toy_risk_plan(jnp.asarray(lam))
    u0 = br.controls[0][0, :, 0]
    opp = br.states[1][:, 1:, 0]
    g = jax.grad(_entropic_ego_cost)(u0, opp, lam)
    np.testing.assert_allclose(np.asarray(g), 0.0, atol=1e-9)
    shift = np.abs(np.asarray(u0 - expected.controls[0][0, :, 0])).max()
    assert shift > 1e-3, f"risk aversion did not change the plan ({shift:.1e})"
    near = _toy_risk_plan(jnp.asarray(1e-6)).controls[0]
    np.testing.assert_allclose(near, expected.controls[0], atol=1e-6)


def test_contingency_gradients_match_finite_differences():
    """d(ego's first control, opponent's plan in branch 0)/d(weight of hypothesis 0, its
    goal, the other goal) at t_b = 2 of 4: implicit differentiation vs central
    differences of re-solves."""
    cg = ContingencyGame(TOY_BASE, 2)

    def outputs(theta):
        w = jnp.stack([theta[0], 1.0 - theta[0]])
        goals = jnp.stack([jnp.stack([1.0, theta[1]]), jnp.stack([1.0, theta[2]])])
        sol = solve_game(
            cg.game, cg.initial_state(TOY_X, 2), ContingencyParams(w, goals), solver=TIGHT
        )
        br = cg.branches(sol.trajectory)
        return jnp.concatenate([br.controls[0][:, :, 0].reshape(-1), br.states[1][0, -1]])

    theta = jnp.array([0.3, -0.8, 0.6])
    jac = np.asarray(jax.jit(jax.jacobian(outputs))(theta))
    f = jax.jit(outputs)
    h = 1e-5
    fd = np.stack(
        [
            (np.asarray(f(theta.at[i].add(h))) - np.asarray(f(theta.at[i].add(-h)))) / (2 * h)
            for i in range(3)
        ],
        axis=1,
    )
    assert np.abs(fd).min(axis=0).max() > 1e-3 and np.abs(fd[:, 0]).max() > 1e-2
    np.testing.assert_allclose(jac, fd, rtol=1e-5, atol=1e-8)


def test_bad_arguments_are_refused():
    with pytest.raises(ValueError, match="hypotheses"):
        ContingencyGame(BASE, 0)
    with pytest.raises(ValueError, match="unused_weight"):
        ContingencyGame(BASE, 2, unused_weight=0.0)
