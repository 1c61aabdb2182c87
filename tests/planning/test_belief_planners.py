"""B-PinE, B-MAP and St-BP: what they believe and how they play on it.

The belief planners are checked with a *stub belief model* (`Blobs`): posterior and prior
samples from two well-separated Gaussian blobs with known means and exact shares (the
first `round(share * n)` samples come from blob 0), so that the hypotheses k-means must
find are known in closed form. On the linear-quadratic toy game (`tests/_toy.py`) the
equilibria, contingency games included, are solutions of linear systems: `_LQ` builds
them independently in numpy (open-loop Nash: each player's cost gradient in its own
controls is zero), and the executed controls of every simulated step are compared with
the reference computed from the recorded state and belief.

The end-to-end runs on the intersection (every planner, the pretrained model) are the
expensive part: one short batch per planner (compilation dominates).
"""

import jax

jax.config.update("jax_enable_x64", True)

import equinox as eqx  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from _toy import ToyLine  # noqa: E402

from inverse_games.inference import pretrained  # noqa: E402
from inverse_games.planning import (  # noqa: E402
    BMAP,
    BeliefSettings,
    BPinE,
    MaximumLikelihood,
    StaticPrior,
)
from inverse_games.simulation import GroundTruth, simulate  # noqa: E402

TOY = ToyLine()
T = TOY.horizon  # 4: the first T steps plan on the prior
STEPS = TOY.episode_steps  # 10
# Three toy episodes: ego start, true opponent goal (the ego's own goal is 1).
TOY_X0 = jnp.array([[0.1, 0.0, 0.0, 0.0], [-0.15, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0]])
TRUE_GOALS = np.array([0.6, -0.5, 0.1])
TOY_PARAMS = jnp.stack([jnp.ones(3), jnp.asarray(TRUE_GOALS)], axis=1)
SETTINGS = BeliefSettings(samples=200, hypotheses=2)

# The blobs (1-D hidden goal). Listed light-first on purpose: k-means sorts its clusters
# heaviest first, and the planners then re-order them to the previous step's hypotheses.
POST_MEANS, POST_SHARE = (0.5, -0.6), 0.7  # 70 % at +0.5, 30 % at -0.6
PRIOR_MEANS, PRIOR_SHARE = (0.3, -0.4), 0.6  # 60 % at +0.3, 40 % at -0.4
BLOB_STD = 0.03


class Blobs(eqx.Module):
    """Stub belief model: samples of two Gaussian blobs, blob 0 holding `share` of them
    exactly. With `follow`, the posterior blobs are shifted by the observation's
    second-to-last entry (the toy's opponent position at the window's last step), so a
    belief reveals which window it was given."""

    post_means: jax.Array
    prior_means: jax.Array
    std: jax.Array
    post_share: float = eqx.field(static=True)
    prior_share: float = eqx.field(static=True)
    obs_dim: int = eqx.field(static=True)
    follow: bool = eqx.field(static=True, default=False)

    @staticmethod
    def _draw(means, share, std, n, key):
        n0 = round(share * n)
        centre = jnp.where(jnp.arange(n)[:, None] < n0, means[0], means[1])
        return centre + std * jax.random.normal(key, centre.shape, centre.dtype)

    def sample_posterior(self, observation, n, *, key):
        assert observation.shape == (self.obs_dim,), observation.shape  # at trace time
        means = self.post_means + (observation[-2] if self.follow else 0.0)
        return self._draw(means, self.post_share, self.std, n, key)

    def sample_prior(self, n, *, key):
        return self._draw(self.prior_means, self.prior_share, self.std, n, key)


def blobs(post=POST_MEANS, prior=PRIOR_MEANS, std=BLOB_STD, *, post_share=POST_SHARE, **kw):
    return Blobs(
        post_means=jnp.asarray(post, jnp.float64)[:, None],
        prior_means=jnp.asarray(prior, jnp.float64)[:, None],
        std=jnp.asarray(std, jnp.float64),
        post_share=post_share,
        prior_share=kw.pop("prior_share", PRIOR_SHARE),
        obs_dim=T * 2,  # the toy observes the opponent's (p, v) at every window step
        **kw,
    )


def simulate_toy(planner, key=0):
    batch = simulate(
        TOY, TOY_X0, TOY_PARAMS, steps=STEPS, planner=planner, key=jax.random.PRNGKey(key)
    )
    assert not np.asarray(batch.failures).any()
    assert not np.asarray(batch.ego_failures).any()
    assert not np.asarray(batch.ego_fallback).any()
    return batch


# ---- an independent linear-quadratic reference ---------------------------------------------
class _LQ:
    """Open-loop equilibria of the toy game (`ToyLine`: double integrators, stage cost
    `(p_i - g_i)^2 + w u_i^2 + c (p_0 - p_1)^2` at `t = 1..T`) and of its contingency
    game (the ego's controls shared for the first `tb` steps, one opponent per
    hypothesis), in numpy: positions are `p = a + M u`, every stationarity condition is
    affine in the controls, and the linear system is solved directly."""

    def __init__(self, scenario: ToyLine):
        self.dt, self.w, self.c, self.T = (
            scenario.dt,
            scenario.control_weight,
            scenario.coupling,
            scenario.horizon,
        )
        t, s = np.meshgrid(np.arange(self.T), np.arange(self.T), indexing="ij")
        self.M = np.where(s <= t, self.dt**2 * (t - s + 0.5), 0.0)

    def _free(self, x):
        steps = np.arange(1, self.T + 1) * self.dt
        return x[0] + steps * x[1], x[2] + steps * x[3]

    def ego_plan(self, x, ego_goal, hyps, weights, tb):
        """The ego's controls `(K, T)` of every branch, given the joint state `x` (4,)."""
        T, K, M, w, c = self.T, len(hyps), self.M, self.w, self.c
        a0, a1 = self._free(np.asarray(x, float))
        n_v = tb + K * (T - tb)
        select = np.zeros((K, T, n_v))  # u_0^k = select[k] @ v
        for k in range(K):
            select[k, np.arange(tb), np.arange(tb)] = 1.0
            select[k, np.arange(tb, T), tb + k * (T - tb) + np.arange(T - tb)] = 1.0

        def residual(z):
            v, u1 = z[:n_v], z[n_v:].reshape(K, T)
            ego, opp = np.zeros(n_v), []
            for k in range(K):
                u0 = select[k] @ v
                p0, p1 = a0 + M @ u0, a1 + M @ u1[k]
                ego += (
                    weights[k]
                    * select[k].T
                    @ (M.T @ (p0 - ego_goal) + w * u0 + c * M.T @ (p0 - p1))
                )
                opp.append(M.T @ (p1 - hyps[k]) + w * u1[k] - c * M.T @ (p0 - p1))
            return np.concatenate([ego, *opp])

        n = n_v + K * T
        b = residual(np.zeros(n))
        A = np.stack([residual(e) - b for e in np.eye(n)], axis=1)
        v = np.linalg.solve(A, -b)[:n_v]
        return np.stack([select[k] @ v for k in range(K)])

    def nash_first(self, x, goals):
        """First controls `(u_0, u_1)` of the ordinary game with goals `(g_0, g_1)`."""
        a0, a1 = self._free(np.asarray(x, float))
        M, w, c, T = self.M, self.w, self.c, self.T

        def residual(z):
            u0, u1 = z[:T], z[T:]
            p0, p1 = a0 + M @ u0, a1 + M @ u1
            return np.concatenate(
                [
                    M.T @ (p0 - goals[0]) + w * u0 + c * M.T @ (p0 - p1),
                    M.T @ (p1 - goals[1]) + w * u1 - c * M.T @ (p0 - p1),
                ]
            )

        b = residual(np.zeros(2 * T))
        A = np.stack([residual(e) - b for e in np.eye(2 * T)], axis=1)
        z = np.linalg.solve(A, -b)
        return z[0], z[T]


LQ = _LQ(TOY)


def test_lq_reference_reproduces_the_simulated_ground_truth():
    # The reference's game is the toy's: the simulator's GT run (both agents play the
    # true game) applies the reference's first controls at every recorded state.
    batch = simulate_toy(GroundTruth(TOY))
    states, controls = np.asarray(batch.states), np.asarray(batch.controls)
    for e in range(3):
        for t in range(STEPS):
            u = LQ.nash_first(states[e, t], (1.0, TRUE_GOALS[e]))
            np.testing.assert_allclose(controls[e, t], u, atol=1e-7)
    # The GT belief is the truth.
    truth = np.broadcast_to(TRUE_GOALS[:, None], (3, STEPS))
    np.testing.assert_array_equal(batch.beliefs.hypotheses[..., 0, 0], truth)


def _check_executed(batch, ego_belief):
    """Every executed step against the LQ reference: the ego plays `ego_belief(e, t) ->
    (hyps, weights, tb)`, the opponent the true game."""
    states, controls = np.asarray(batch.states), np.asarray(batch.controls)
    for e in range(states.shape[0]):
        for t in range(STEPS):
            hyps, weights, tb = ego_belief(e, t)
            plans = LQ.ego_plan(states[e, t], 1.0, hyps, weights, tb)
            executed = plans[int(np.argmax(weights)), 0]
            np.testing.assert_allclose(controls[e, t, 0], executed, atol=1e-7, err_msg=f"{e},{t}")
            _, opp = LQ.nash_first(states[e, t], (1.0, TRUE_GOALS[e]))
            np.testing.assert_allclose(controls[e, t, 1], opp, atol=1e-7)


# ---- B-PinE and B-MAP beliefs ---------------------------------------------------------------
@pytest.fixture(scope="module")
def bpine_batch():
    return simulate_toy(BPinE(TOY, blobs(), SETTINGS))


@pytest.fixture(scope="module")
def bmap_batch():
    return simulate_toy(BMAP(TOY, blobs(), SETTINGS))


def test_bpine_belief_is_the_blobs_means_and_shares(bpine_batch):
    hyps = np.asarray(bpine_batch.beliefs.hypotheses)  # (E, S, K, d)
    weights = np.asarray(bpine_batch.beliefs.weights)
    assert hyps.shape == (3, STEPS, 2, 1) and weights.shape == (3, STEPS, 2)
    se = BLOB_STD / np.sqrt(0.3 * SETTINGS.samples)  # standard error of the lighter mean
    # Before a full window (t < T): the prior's blobs; then the posterior's. The order is
    # aligned with the previous step's hypotheses (first: the box spread -0.5, 0.5), not
    # k-means' heaviest-first: lighter blob first in both phases here.
    prior_order, post_order = (-0.4, 0.3), (-0.6, 0.5)
    np.testing.assert_allclose(
        hyps[:, :T, :, 0], np.broadcast_to(prior_order, (3, T, 2)), atol=6 * se
    )
    np.testing.assert_allclose(weights[:, :T], np.broadcast_to((0.4, 0.6), (3, T, 2)), atol=1e-12)
    later = STEPS - T
    np.testing.assert_allclose(
        hyps[:, T:, :, 0], np.broadcast_to(post_order, (3, later, 2)), atol=6 * se
    )
    np.testing.assert_allclose(
        weights[:, T:], np.broadcast_to((0.3, 0.7), (3, later, 2)), atol=1e-12
    )
    # Common random numbers: the stub ignores the observation, so the same per-episode
    # key gives the very same clusters at every step of a phase ...
    np.testing.assert_array_equal(
        hyps[:, T:], np.broadcast_to(hyps[:, T : T + 1], hyps[:, T:].shape)
    )
    np.testing.assert_array_equal(hyps[:, :T], np.broadcast_to(hyps[:, :1], hyps[:, :T].shape))
    # ... but every episode has its own key (its own sampling noise).
    assert len({float(h) for h in hyps[:, -1, 0, 0]}) == 3


def test_bpine_plays_the_lq_contingency_game_of_its_belief(bpine_batch):
    # Branching at the horizon: one ego plan for both hypotheses, minimising the
    # weighted costs (weights far above min_weight, so not floored).
    beliefs = bpine_batch.beliefs
    hyps, weights = np.asarray(beliefs.hypotheses[..., 0]), np.asarray(beliefs.weights)
    _check_executed(bpine_batch, lambda e, t: (hyps[e, t], weights[e, t], T))
    # The robust plan differs from playing either hypothesis alone (the test has power).
    x = np.asarray(bpine_batch.states[0, STEPS - 1])
    shared = LQ.ego_plan(x, 1.0, hyps[0, -1], weights[0, -1], T)[0, 0]
    for h in hyps[0, -1]:
        assert abs(shared - LQ.ego_plan(x, 1.0, [h], [1.0], 0)[0, 0]) > 1e-3


def test_observed_equilibria_change_nothing_when_the_equilibrium_is_unique(bpine_batch):
    """The toy game's equilibrium is unique (linear-quadratic): the braking chain of the
    default `equilibria="observed"` converges to it too, so the executed controls are the
    tracked planner's (one solve per step), to the solver's tolerance."""
    assert BPinE(TOY, blobs(), SETTINGS).equilibria == "observed"
    tracked = simulate_toy(BPinE(TOY, blobs(), SETTINGS, equilibria="tracked"))
    np.testing.assert_allclose(bpine_batch.controls, tracked.controls, atol=1e-7)
    np.testing.assert_allclose(bpine_batch.states, tracked.states, atol=1e-7)


def test_bpine_branching_at_zero_plays_the_heaviest_hypothesis_like_bmap(bmap_batch):
    # t_b = 0: independent branches, the executed one is the heaviest's: B-MAP's plan.
    batch = simulate_toy(BPinE(TOY, blobs(), SETTINGS, branching_time=0))
    np.testing.assert_allclose(batch.controls, bmap_batch.controls, atol=1e-7)
    np.testing.assert_allclose(batch.states, bmap_batch.states, atol=1e-7)
    hyps, weights = np.asarray(batch.beliefs.hypotheses[..., 0]), np.asarray(batch.beliefs.weights)
    _check_executed(batch, lambda e, t: (hyps[e, t], weights[e, t], 0))


def test_bmap_estimate_is_the_heavier_blob_mean_and_it_plays_it(bmap_batch):
    hyps = np.asarray(bmap_batch.beliefs.hypotheses)
    weights = np.asarray(bmap_batch.beliefs.weights)
    assert hyps.shape == (3, STEPS, 1, 1)
    np.testing.assert_array_equal(weights, 1.0)
    se = BLOB_STD / np.sqrt(0.6 * SETTINGS.samples)
    np.testing.assert_allclose(hyps[:, :T, 0, 0], 0.3, atol=6 * se)  # the prior's heavier
    np.testing.assert_allclose(hyps[:, T:, 0, 0], 0.5, atol=6 * se)  # the posterior's
    _check_executed(bmap_batch, lambda e, t: (hyps[e, t, :, 0], [1.0], 0))


def test_bmap_reads_the_window_ending_at_the_present_state():
    # With `follow`, the posterior's heavy blob sits at 0.5 + the opponent position of
    # the window's last step. The estimate minus the opponent's position at step t is
    # then the same at every t >= T (common random numbers): the window ends at row t.
    batch = simulate_toy(BMAP(TOY, blobs(follow=True), SETTINGS))
    est = np.asarray(batch.beliefs.hypotheses[:, T:, 0, 0])
    opp = np.asarray(batch.states[:, T:STEPS, 2])
    offset = est - opp
    assert np.ptp(opp, axis=1).min() > 1e-2  # the opponent does move
    # Samples are drawn in single precision (`sampling_dtype`): equal to 1e-6, far below
    # the opponent's 1e-2 motion per step that a window off by one row would show.
    np.testing.assert_allclose(offset, offset[:, :1] + 0 * offset, atol=1e-6)
    np.testing.assert_allclose(offset, 0.5, atol=0.02)


def test_bpine_with_one_point_mass_plays_like_bmap_and_the_ordinary_game():
    # Every sample at g*: both hypotheses are g* (weights 1 and 0, floored to
    # min_weight): the contingency game is the ordinary game with g*.
    g = -0.3
    point = blobs(post=(g, g), prior=(g, g), std=0.0)
    exact = BeliefSettings(samples=200, hypotheses=2, sampling_dtype="model")  # g in float64
    bpine = simulate_toy(BPinE(TOY, point, exact))
    bmap = simulate_toy(BMAP(TOY, point, exact))
    np.testing.assert_allclose(bpine.beliefs.hypotheses, g, atol=1e-15)
    np.testing.assert_allclose(bmap.beliefs.hypotheses, g, atol=1e-15)
    np.testing.assert_allclose(bpine.controls[:, :, 0], bmap.controls[:, :, 0], atol=1e-8)
    np.testing.assert_allclose(bpine.states, bmap.states, atol=1e-8)
    _check_executed(bpine, lambda e, t: ([g], [1.0], 0))


# ---- St-BP ----------------------------------------------------------------------------------
def test_static_prior_keeps_one_prior_draw_and_plays_it():
    # The posterior far away at 0.8, the prior one blob N(-0.2, 0.1^2).
    batch = simulate_toy(StaticPrior(TOY, blobs(post=(0.8, 0.8), prior=(-0.2, -0.2), std=0.1)))
    hyps = np.asarray(batch.beliefs.hypotheses)
    assert hyps.shape == (3, STEPS, 1, 1)
    np.testing.assert_array_equal(batch.beliefs.weights, 1.0)
    # Constant over the episode, different between episodes (one draw each) ...
    np.testing.assert_array_equal(hyps, np.broadcast_to(hyps[:, :1], hyps.shape))
    draws = hyps[:, 0, 0, 0]
    assert len(set(draws.tolist())) == 3
    # ... a draw of the prior, not of the posterior, nor the mean of many draws (within
    # 4 standard errors, 0.03, of -0.2 for as many draws as B-MAP's 200).
    assert np.all(np.abs(draws + 0.2) < 5 * 0.1), draws
    assert np.abs(draws + 0.2).max() > 0.03, draws
    _check_executed(batch, lambda e, t: ([draws[e]], [1.0], 0))


# ---- settings -------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("make", "words"),
    [
        (lambda: BeliefSettings(hypotheses=0), "hypotheses must be >= 1"),
        (lambda: BeliefSettings(samples=2, hypotheses=3), "samples (2) must be >= hypotheses"),
        (lambda: BeliefSettings(kmeans_iterations=0), "kmeans_iterations"),
        (lambda: BeliefSettings(kmeans_restarts=0), "kmeans_restarts"),
        (lambda: BPinE(TOY, blobs(), branching_time=99), "branching_time must be in 0..4"),
        (lambda: BPinE(TOY, blobs(), branching_time=-1), "branching_time must be in 0..4"),
        (lambda: BPinE(TOY, blobs(), branching_time="sometimes"), "'sometimes'"),
        (lambda: BPinE(TOY, blobs(), min_weight=0.5), "min_weight must be in [0, 1/K)"),
        (lambda: BPinE(TOY, blobs(), min_weight=-0.01), "min_weight must be in [0, 1/K)"),
        (
            lambda: BPinE(TOY, blobs(), BeliefSettings(hypotheses=4), min_weight=0.3),
            "got 0.3",
        ),
        (lambda: BPinE(TOY, blobs(), merge_distance=-0.1), "merge_distance must be >= 0"),
        (lambda: BPinE(TOY, blobs(), risk_aversion=-1.0), "risk_aversion must be >= 0"),
        (lambda: BPinE(TOY, blobs(), risk_aversion=float("nan")), "risk_aversion must be"),
    ],
)
def test_bad_settings_raise_clear_errors(make, words):
    with pytest.raises(ValueError) as err:
        make()
    assert words in str(err.value)


def test_clusters_near_the_heaviest_or_light_are_merged_into_it():
    """`pruned`: a cluster within `merge_distance` of the heaviest (or lighter than
    `prune_weight`) hands it its weight and takes its hypothesis; a far, heavy enough
    one is kept; the weights still sum to one."""
    hyps = jnp.array(
        [
            [[0.0, 0.0], [0.03, 0.04]],  # 0.05 apart: one intent cut in halves
            [[0.0, 0.0], [0.3, 0.4]],  # 0.5 apart: two intents
            [[0.0, 0.0], [0.3, 0.4]],  # far, but too light
        ]
    )
    weights = jnp.array([[0.45, 0.55], [0.45, 0.55], [0.99, 0.01]])
    planner = BPinE(TOY, blobs(), BeliefSettings(hypotheses=2), merge_distance=0.1 / np.sqrt(8))
    h, w = (np.asarray(a) for a in planner.pruned(hyps, weights))
    np.testing.assert_allclose(w, [[0.0, 1.0], [0.45, 0.55], [1.0, 0.0]])
    np.testing.assert_array_equal(h[0], [[0.03, 0.04], [0.03, 0.04]])
    np.testing.assert_array_equal(h[1], np.asarray(hyps[1]))
    np.testing.assert_array_equal(h[2], [[0.0, 0.0], [0.0, 0.0]])
    # merge_distance 0 (the paper's planner) keeps the halves apart.
    h0, w0 = BPinE(TOY, blobs(), BeliefSettings(hypotheses=2), merge_distance=0.0).pruned(
        hyps, weights
    )
    np.testing.assert_allclose(np.asarray(w0[0]), [0.45, 0.55])


def test_valid_settings_at_the_limits_are_accepted():
    for tb in (0, T, "horizon", "divergence"):
        assert BPinE(TOY, blobs(), branching_time=tb).branching_time == tb
    BPinE(TOY, blobs(), min_weight=0.0)
    BeliefSettings(samples=2, hypotheses=2)


# ---- every planner end to end on the intersection -----------------------------------------
E_INT, S_INT = 2, 20  # beyond the first window (15 steps): the posterior is used too


@pytest.fixture(scope="module")
def intersection():
    run = pretrained()
    scenario = run.scenario
    keys = jax.vmap(lambda i: jax.random.fold_in(jax.random.PRNGKey(7), i))(jnp.arange(E_INT))
    x0, params = scenario.sample_episodes(keys)
    return scenario, run.model, x0, params


PLANNERS = {
    "GT": lambda s, m: GroundTruth(s),
    "B-PinE": lambda s, m: BPinE(s, m, BeliefSettings(samples=100)),
    "B-MAP": lambda s, m: BMAP(s, m, BeliefSettings(samples=100)),
    "St-BP": lambda s, m: StaticPrior(s, m),
    # R-MLE shares BP-MLE's compiled steps but for its first estimate (covered by
    # tests/planning/test_mle.py on the toy game and the intersection's gradient step).
    "BP-MLE": lambda s, m: MaximumLikelihood.from_prior(s, m),
}


@pytest.mark.parametrize("name", list(PLANNERS))
def test_every_planner_runs_an_intersection_episode(intersection, name):
    scenario, model, x0, params = intersection
    batch = simulate(
        scenario,
        x0,
        params,
        steps=S_INT,
        planner=PLANNERS[name](scenario, model),
        key=jax.random.PRNGKey(3),
    )
    k = 2 if name == "B-PinE" else 1
    hyps, weights = np.asarray(batch.beliefs.hypotheses), np.asarray(batch.beliefs.weights)
    assert hyps.shape == (E_INT, S_INT, k, 2)
    assert weights.shape == (E_INT, S_INT, k)
    np.testing.assert_allclose(weights.sum(axis=-1), 1.0, atol=1e-12)
    assert np.all(weights >= 0)
    lo, hi = (np.asarray(b) for b in scenario.hidden_box)
    assert np.all(hyps >= lo - 1e-12) and np.all(hyps <= hi + 1e-12)
    controls = np.asarray(batch.controls)
    assert controls.shape == (E_INT, S_INT, 4) and np.isfinite(controls).all()
    assert np.isfinite(np.asarray(batch.states)).all()
    bound = np.array([scenario.max_acceleration, scenario.max_steering] * 2)
    assert np.all(np.abs(controls) <= bound + 1e-9)
    assert batch.ego_iterations.shape == (E_INT, S_INT)
    # The ego's own new plan was executed at (nearly) every step (0: new plan, 1: the
    # previous one, 2: braking), so the controls checked are the planner's.
    assert batch.ego_fallback.shape == (E_INT, S_INT)
    assert np.mean(np.asarray(batch.ego_fallback) == 0) >= 0.9
    truth = np.asarray(jax.vmap(scenario.truth)(params))
    if name == "GT":
        np.testing.assert_array_equal(
            hyps[:, :, 0], np.broadcast_to(truth[:, None], (E_INT, S_INT, 2))
        )
        # GT's plan is the shared game's: the ego moves as in the planner-free run.
        free = simulate(scenario, x0, params, steps=S_INT)
        np.testing.assert_allclose(batch.states, free.states, atol=1e-8)
    if name != "GT":
        # Until the first window is seen: one estimate per episode (R-MLE, BP-MLE), or
        # the same prior clusters at every step (B-PinE, B-MAP: common random numbers);
        # St-BP keeps its one prior draw throughout.
        kept = S_INT if name == "St-BP" else scenario.horizon
        np.testing.assert_array_equal(
            hyps[:, :kept], np.broadcast_to(hyps[:, :1], hyps[:, :kept].shape)
        )
    if name not in ("GT", "St-BP"):
        # The first window changes the belief: the posterior's clusters in every episode;
        # gradient steps in at least one (a window that hardly depends on the goal, as
        # early in an episode, can stop the descent at once: step < tolerance).
        moved = np.abs(hyps[:, kept] - hyps[:, kept - 1]).max(axis=(1, 2)) > 1e-6
        assert moved.all() if name in ("B-PinE", "B-MAP") else moved.any()


def test_hedge_memory_lets_a_shrinking_hypothesis_fade_geometrically():
    """At step T the belief switches from the prior's blobs (light share 0.4) to the
    posterior's (light share 0.3). With `hedge_memory = m` the light hypothesis keeps its
    prior goal while its share is below `m` times its last (renormalised) weight: the
    weights follow that recursion exactly, then the posterior's share takes over."""
    m = 0.9
    batch = simulate_toy(BPinE(TOY, blobs(), SETTINGS, hedge_memory=m))
    plain = simulate_toy(BPinE(TOY, blobs(), SETTINGS))
    hyps, weights = np.asarray(batch.beliefs.hypotheses[..., 0]), np.asarray(batch.beliefs.weights)
    ref_h, ref_w = np.asarray(plain.beliefs.hypotheses[..., 0]), np.asarray(plain.beliefs.weights)
    # A steady belief (the prior phase): no change.
    np.testing.assert_array_equal(hyps[:, :T], ref_h[:, :T])
    np.testing.assert_array_equal(weights[:, :T], ref_w[:, :T])
    expected, last, held_steps = [], 0.4, 0
    for _ in range(T, STEPS):
        if 0.3 < m * last:
            w = np.array([m * last, 0.7]) / (m * last + 0.7)
            held_steps += 1
        else:
            w = np.array([0.3, 0.7])
        expected.append(w)
        last = w[0]
    assert held_steps == 2  # 0.36 -> 0.340, then 0.306 -> 0.304, then 0.274 < 0.3
    np.testing.assert_allclose(weights[:, T:], np.broadcast_to(expected, (3, STEPS - T, 2)))
    # While held, the light hypothesis is the last prior-phase one; then the posterior's.
    np.testing.assert_array_equal(hyps[:, T : T + 2, 0], np.repeat(ref_h[:, T - 1 : T, 0], 2, 1))
    np.testing.assert_array_equal(hyps[:, T + 2 :, 0], ref_h[:, T + 2 :, 0])
    with pytest.raises(ValueError, match="hedge_memory must be in"):
        BPinE(TOY, blobs(), hedge_memory=1.0)


# ---- a camera in the loop ---------------------------------------------------------------------
class SeesGoal(eqx.Module):
    """A stub camera for the toy: every step's "features" are the episode's true goal and
    the present opponent position, so the belief can be checked to have read them."""

    def init(self, scenario, initial_states, true_params, *, key):
        return {"goal": np.asarray(true_params)[:, 1]}

    def features(self, looks, states, t):
        return jnp.stack([jnp.asarray(looks["goal"]), jnp.asarray(states)[:, 2]], axis=1)


class ReadsFrames(Blobs):
    """Blobs whose posterior sits at the frame's goal, with or without a window."""

    def sample_posterior(self, observation, n, *, key, features=None):
        assert features is not None and features.shape == (2,)
        return features[0] + self.std * jax.random.normal(key, (n, 1), features.dtype)


def test_bpine_with_a_camera_believes_the_frame_from_the_first_step():
    """With a perception the belief reads the frame at every step, before the first
    window too (where it would otherwise plan on the prior)."""
    base = blobs()
    model = ReadsFrames(**{f: getattr(base, f) for f in base.__dataclass_fields__})
    # No merging: the weighted mean of both halves of the unimodal posterior is the goal
    # (merged, the hypothesis is the heavier half's mean, about a std/2 off).
    planner = BPinE(TOY, model, SETTINGS, perception=SeesGoal(), merge_distance=0.0)
    batch = simulate(
        TOY, TOY_X0, TOY_PARAMS, steps=STEPS, planner=planner, key=jax.random.PRNGKey(0)
    )
    hyps = np.asarray(batch.beliefs.hypotheses)  # (E, S, K, 1)
    weights = np.asarray(batch.beliefs.weights)
    believed = np.sum(hyps[..., 0] * weights, axis=-1)  # the weighted mean, per step
    np.testing.assert_allclose(believed, np.repeat(TRUE_GOALS[:, None], STEPS, 1), atol=0.02)
