"""R-MLE / BP-MLE planners: against the closed-form descent of the linear-quadratic toy
game, finite differences on the intersection, and end to end through `simulate`.

On the toy game (`tests/_toy.py`) the equilibrium is affine in the hidden goal, so a
window's loss is the quadratic `|a + B g - y|^2` with `a`, `B` from two direct solves:
its projected gradient descent is computed here in numpy (closed-form gradient) and the
planner must reproduce it step for step. Windows are "informative and noise-free": the
observed states are the open-loop equilibrium of the true game, whose MLE is the truth.
"""

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from _toy import ToyLine  # noqa: E402

from inverse_games.games import solve_games  # noqa: E402
from inverse_games.inference import StructuredVAE, VAEConfig  # noqa: E402
from inverse_games.planning import MaximumLikelihood, MLEConfig, window_loss  # noqa: E402
from inverse_games.scenarios import Intersection  # noqa: E402
from inverse_games.simulation import STEP_SOLVER, History, simulate  # noqa: E402

TOY = ToyLine()
TRUE_GOALS = np.array([0.5, -0.6, 0.9])  # hidden goals of the toy episodes, in [-1, 1]
TOY_X0 = jnp.array([[0.1, 0.0, 0.0, 0.0], [-0.1, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0]])
KEY = jax.random.PRNGKey(0)


def _equilibrium_states(scenario, x0, params):
    """`(E, T + 1, nx)` open-loop equilibrium states of the true game from `x0`. With the
    options of the planner's own solves: one compilation serves both."""
    game = scenario.game()
    n_z = game.mcp_size(x0.dtype, params[0])
    sol = solve_games(
        game,
        x0,
        params,
        warm_starts=jnp.zeros((x0.shape[0], n_z)),
        solver=STEP_SOLVER,
        accept=scenario.admissible,
    )
    assert bool(jnp.all(sol.converged))
    return jnp.concatenate(sol.states, axis=-1)


@pytest.fixture(scope="module")
def toy():
    """Toy episodes, their informative window (`History` at `t = T`) and the affine
    observation model `y(g) = a + B g` of that window."""
    x0 = TOY_X0
    params = jnp.stack([jnp.ones(3), jnp.asarray(TRUE_GOALS)], axis=1)
    states = _equilibrium_states(TOY, x0, params)
    history = History(states=states, t=jnp.asarray(TOY.horizon, jnp.int32))

    def observed(goal):
        p = params.at[:, 1].set(goal)
        return np.asarray(jax.vmap(TOY.observe)(_equilibrium_states(TOY, x0, p)[:, 1:]))

    a = observed(0.0).reshape(3, -1)
    b = observed(1.0).reshape(3, -1) - a
    # The affine structure holds (a property of LQ games), so the quadratic is exact.
    np.testing.assert_allclose(observed(-0.7).reshape(3, -1), a - 0.7 * b, atol=1e-12)
    y = np.asarray(jax.vmap(TOY.observe)(states[:, 1:])).reshape(3, -1)
    return x0, params, history, a, b, y


def _reference(g, a, b, y, config: MLEConfig, calls: int = 1):
    """Projected gradient descent on `|a + b g - y|^2` (1-D `g` per episode), `calls`
    simulation steps of at most `config.steps` steps each: final `g` and steps taken."""
    g, taken = np.array(g, float), np.zeros(len(g), int)
    for e in range(len(g)):
        for _ in range(calls):
            for _ in range(config.steps):
                grad = 2.0 * b[e] @ (a[e] + b[e] * g[e] - y[e])
                step = config.learning_rate * np.clip(grad, -config.clip, config.clip)
                new = np.clip(g[e] - step, -1.0, 1.0)
                if abs(new - g[e]) < config.tolerance:
                    break
                g[e], taken[e] = new, taken[e] + 1
    return g, taken


def test_r_mle_recovers_the_true_goal_of_an_informative_window(toy):
    x0, params, history, a, b, y = toy
    # The closed-form MLE of the noise-free window is the truth.
    mle = np.einsum("ek,ek->e", b, y - a) / np.sum(b**2, axis=1)
    np.testing.assert_allclose(mle, TRUE_GOALS, atol=1e-10)
    planner = MaximumLikelihood.uniform(TOY)
    guess = np.array([-0.9, 0.9, -0.2])
    carry = planner.init_from(x0, params, guess[:, None])
    for _ in range(8):
        plan, carry = planner.plan(carry, history, key=KEY)
    estimate = np.asarray(carry.estimate)[:, 0]
    expected, taken = _reference(guess, a, b, y, planner.config, calls=8)
    np.testing.assert_allclose(estimate, expected, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(np.asarray(carry.gradient_steps), taken)
    # Stopped by the tolerance near the optimum: within tolerance / (lr * curvature).
    curvature = 2.0 * np.sum(b**2, axis=1)
    floor = planner.config.tolerance / (planner.config.learning_rate * curvature)
    assert np.all(np.abs(estimate - TRUE_GOALS) <= 1.01 * floor), estimate - TRUE_GOALS
    # The plan is made with the estimate (one hypothesis of weight one); its iterations
    # count every window solve (one Newton step each in an LQ game) and the plan's own.
    np.testing.assert_array_equal(np.asarray(plan.belief.hypotheses)[:, :, 0], estimate[:, None])
    np.testing.assert_array_equal(np.asarray(plan.belief.weights), np.ones((3, 1)))
    assert bool(jnp.all(plan.ok)) and not bool(jnp.any(carry.window_failures))
    # In this last call every episode evaluated one gradient and stopped on it.
    np.testing.assert_array_equal(np.asarray(plan.iterations), 1 + 1)


@pytest.mark.parametrize(
    "options, guess",
    [
        ({}, [-0.9, 0.9, -0.2]),  # the paper's settings
        ({"learning_rate": 1.0, "clip": 0.05, "steps": 3}, [-0.9, 0.9, -0.2]),  # clip binds
        ({"learning_rate": 0.2, "steps": 1}, [-0.9, 0.9, -0.95]),  # overshoots the box
        ({"tolerance": 0.02}, [0.45, -0.9, 0.9]),  # stops early (per episode)
    ],
)
def test_projected_step_respects_box_clip_and_tolerance(toy, options, guess):
    x0, params, history, a, b, y = toy
    planner = MaximumLikelihood.uniform(TOY, **options)
    carry = planner.init_from(x0, params, np.asarray(guess)[:, None])
    new, _ = planner.estimate(carry, history)
    estimate = np.asarray(new.estimate)[:, 0]
    expected, taken = _reference(guess, a, b, y, planner.config)
    np.testing.assert_allclose(estimate, expected, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(np.asarray(new.gradient_steps), taken)
    assert np.all((estimate >= -1.0) & (estimate <= 1.0))
    if options.get("clip") == 0.05:  # every step is the clipped one: lr * clip
        np.testing.assert_allclose(np.abs(estimate - guess), 3 * 0.05, atol=1e-12)
    if options.get("learning_rate") == 0.2:  # projected onto the box's edges
        np.testing.assert_array_equal(estimate[1:], [-1.0, 1.0])
    if "tolerance" in options:
        assert taken.min() < planner.config.steps  # some stopped before the budget


def test_compacted_gradient_steps_match_the_reference_descent(toy, monkeypatch):
    """Episodes stopping at different gradient steps: once at most half are still
    descending, the steps run on a sub-batch (`_bucket`; its floor lowered so that the
    three toy episodes use it and the full batch's compilation is the other tests') and
    are scattered back. Every estimate and step count still equals the numpy descent's."""
    from inverse_games.planning import _mle, _mle_descent

    monkeypatch.setattr(_mle_descent, "MIN_BUCKET", 1)
    sizes = []
    real = _mle._compact_step
    monkeypatch.setattr(_mle, "_compact_step", lambda *a: sizes.append(a[-1]) or real(*a))
    x0, params, history, a, b, y = toy
    # Two start at their optimum (they stop at the first step), one far from it.
    guess = np.r_[TRUE_GOALS[:2], -0.9]
    planner = MaximumLikelihood.uniform(TOY)
    carry = planner.init_from(x0, params, guess[:, None])
    new, _ = planner.estimate(carry, history)
    expected, taken = _reference(guess, a, b, y, planner.config)
    np.testing.assert_allclose(np.asarray(new.estimate)[:, 0], expected, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(np.asarray(new.gradient_steps), taken)
    assert taken[:2].tolist() == [0, 0] and taken[2] >= 2, taken
    assert sizes and set(sizes) == {1}  # every step after the first ran compacted


def test_planner_reads_only_the_known_part_of_the_true_parameters(toy):
    x0, params, history, *_ = toy
    planner = MaximumLikelihood.uniform(TOY)
    guess = jnp.full((3, 1), 0.1)
    outs = []
    for hidden in (params[:, 1], -params[:, 1]):  # same known part, other hidden part
        carry = planner.init_from(x0, params.at[:, 1].set(hidden), guess)
        plan, carry = planner.plan(carry, history, key=KEY)
        outs.append((np.asarray(carry.estimate), np.asarray(plan.controls)))
    np.testing.assert_array_equal(outs[0][0], outs[1][0])
    np.testing.assert_array_equal(outs[0][1], outs[1][1])


@pytest.fixture(scope="module")
def toy_model():
    """An untrained model of the toy's windows: its prior samples lie in the box, which
    is all BP-MLE needs of it."""
    config = VAEConfig(latent_dim=2, encoder_widths=(8,), decoder_widths=(8,))
    k = TOY.horizon * 2
    return StructuredVAE(config, jnp.zeros(k), jnp.ones(k), TOY.hidden_box, key=KEY, noise=0.05)


def test_first_estimates_are_uniform_or_a_prior_sample(toy_model):
    x0 = jnp.zeros((400, 4))
    params = jnp.ones((400, 2))
    key = jax.random.split(jax.random.PRNGKey(5), 400)  # one key per episode
    uniform = MaximumLikelihood.uniform(TOY).init(TOY, x0, params, key=key).estimate
    assert uniform.shape == (400, 1)
    # Uniform on [-1, 1]: mean 0 and variance 1/3 (5 standard errors).
    assert abs(float(uniform.mean())) < 5 * np.sqrt(1 / 3 / 400)
    assert abs(float(uniform.var()) - 1 / 3) < 5 * np.sqrt(4 / 45 / 400)
    model = toy_model
    prior = MaximumLikelihood.from_prior(TOY, model).init(TOY, x0, params, key=key).estimate
    draws = jax.vmap(lambda k: model.sample_prior(1, key=k)[0])(key)
    np.testing.assert_array_equal(np.asarray(prior), np.asarray(draws))


@pytest.mark.parametrize("variant", ["R-MLE", "BP-MLE"])
def test_every_variant_runs_an_episode_through_simulate(variant, toy_model):
    planner = (
        MaximumLikelihood.uniform(TOY)
        if variant == "R-MLE"
        else MaximumLikelihood.from_prior(TOY, toy_model)
    )
    # The fixture's episodes (same batch size: the compiled steps are reused).
    x0, params = TOY_X0, jnp.stack([jnp.ones(3), jnp.asarray(TRUE_GOALS)], axis=1)
    batch = simulate(TOY, x0, params, planner=planner, key=jax.random.PRNGKey(3))
    steps, horizon = TOY.episode_steps, TOY.horizon
    hyp = np.asarray(batch.beliefs.hypotheses)
    assert hyp.shape == (3, steps, 1, 1)
    np.testing.assert_array_equal(np.asarray(batch.beliefs.weights), np.ones((3, steps, 1)))
    assert np.all(np.abs(hyp) <= 1.0)
    # No window before step T: the first estimate is kept; from then on it descends.
    np.testing.assert_array_equal(hyp[:, :horizon], np.repeat(hyp[:, :1], horizon, axis=1))
    assert np.all(hyp[:, horizon] != hyp[:, horizon - 1])
    assert not np.asarray(batch.ego_failures).any()
    assert np.all(np.asarray(batch.ego_iterations)[:, horizon:] > 1)  # gradient solves too
    # Six windows of closed-loop play bring the estimate to the truth. Not exactly: the
    # observed states are receding-horizon play, not one open-loop equilibrium, so the
    # window's MLE is off by a little (measured: at most 0.0025 here).
    np.testing.assert_allclose(hyp[:, -1, 0, 0], TRUE_GOALS, atol=0.01)


# ---- the intersection: the gradient through a constrained game ------------------------
def test_intersection_gradient_matches_finite_differences_and_descends():
    scn = Intersection()
    x0 = jnp.stack([scn.approach_state()] * 2)
    goals = jnp.asarray(scn.goal_prior.means)  # left turn, straight
    params = jax.vmap(scn.params)(goals)
    history = History(states=_equilibrium_states(scn, x0, params), t=jnp.asarray(scn.horizon))
    first, seen = history.window(scn.horizon)
    guess = jnp.array([[0.2, -0.12], [0.0, -0.3]])
    # The planner's step with a tiny rate and no clip or box in the way: grad = -step/lr.
    lr = 1e-4
    # Solved to 1e-8 (not the planners' 1e-6): central differences with h = 1e-5 need it.
    tight = STEP_SOLVER
    probe = MaximumLikelihood.uniform(
        scn, learning_rate=lr, clip=1e6, tolerance=0.0, steps=1, solver=tight
    )
    carry = probe.init_from(x0, params, guess)
    stepped, _ = probe.estimate(carry, history)
    grad = np.asarray(guess - stepped.estimate) / lr
    # Central differences of the window loss, warm-started from the solution at `guess`.
    _, (loss0, sol) = window_loss(guess, scn, carry.known, first, seen, carry.window_warm, tight)
    h = 1e-5
    fd = np.zeros((2, 2))
    for i in range(2):
        e = jnp.zeros((2, 2)).at[:, i].set(h)
        up = window_loss(guess + e, scn, carry.known, first, seen, sol.mcp.z, tight)[1][0]
        down = window_loss(guess - e, scn, carry.known, first, seen, sol.mcp.z, tight)[1][0]
        fd[:, i] = np.asarray(up - down) / (2 * h)
    np.testing.assert_allclose(grad, fd, rtol=1e-4, atol=1e-6)
    assert np.all(np.abs(grad) > 1e-3)  # a point where the gradient is informative
    # The paper's settings: one simulation step of descent lowers every window's loss.
    planner = MaximumLikelihood.uniform(scn)
    carry, iterations = planner.estimate(planner.init_from(x0, params, guess), history)
    _, (loss1, _) = window_loss(carry.estimate, scn, carry.known, first, seen, carry.window_warm)
    assert np.all(np.asarray(loss1) < np.asarray(loss0)), (loss0, loss1)
    assert np.all(np.asarray(iterations) >= np.asarray(carry.gradient_steps))


# ---- configuration errors ----------------------------------------------------------------
@pytest.mark.parametrize(
    "options, error, match",
    [
        ({"steps": 0}, ValueError, "steps must be an integer >= 1"),
        ({"steps": 2.5}, ValueError, "steps must be an integer >= 1"),
        ({"learning_rate": 0.0}, ValueError, "learning_rate must be a positive number"),
        ({"learning_rate": float("nan")}, ValueError, "learning_rate must be a positive"),
        ({"clip": -1.0}, ValueError, "clip must be a positive number"),
        ({"tolerance": -1e-4}, ValueError, "tolerance must be a number >= 0"),
        ({"init": "map"}, ValueError, "init must be 'uniform'"),
        ({"solver": "newton"}, TypeError, "solver must be a SemismoothNewton"),
    ],
)
def test_bad_config_is_rejected_with_a_clear_error(options, error, match):
    with pytest.raises(error, match=match):
        MLEConfig(**options)


def test_bad_planner_setup_is_rejected_with_a_clear_error(toy_model):
    with pytest.raises(ValueError, match="needs a prior model"):
        MaximumLikelihood(TOY, MLEConfig(init="prior"))
    with pytest.raises(ValueError, match="would ignore it"):
        MaximumLikelihood(TOY, MLEConfig(), toy_model)
    wrong = StructuredVAE(
        VAEConfig(latent_dim=1, encoder_widths=(4,), decoder_widths=(4,)),
        jnp.zeros(8),
        jnp.ones(8),
        ((-1.0, -1.0), (1.0, 1.0)),
        key=KEY,
        noise=0.05,
    )
    with pytest.raises(ValueError, match="2-dim hidden parameters, the scenario's are 1-dim"):
        MaximumLikelihood.from_prior(TOY, wrong)
    with pytest.raises(ValueError, match=r"estimate has shape \(2, 2\), expected \(2, 1\)"):
        MaximumLikelihood.uniform(TOY).init_from(
            jnp.zeros((2, 4)), jnp.ones((2, 2)), jnp.ones((2, 2))
        )
