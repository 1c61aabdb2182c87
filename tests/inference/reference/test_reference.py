"""Grid reference posteriors against closed forms on the linear-Gaussian toy game, their
cache, and the posterior metrics against closed forms and known mixtures."""

import math
from statistics import NormalDist
from types import SimpleNamespace

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _toy import ToyLine

from inverse_games.games import solve_game
from inverse_games.inference import GameObservationModel, Windows
from inverse_games.inference.reference import _cache as reference_cache
from inverse_games.inference.reference import _grid as reference
from inverse_games.inference.reference._cache import reference_posteriors
from inverse_games.inference.reference._grid import (
    GridPosterior,
    ReferenceCacheError,
    clamped_mass,
    grid_log_likelihood,
    grid_points,
    log_prior_density,
)
from inverse_games.inference.reference._metrics import energy_distance, mixture_modes, mode_mass
from inverse_games.scenarios import GoalMixture
from inverse_games.solver import SemismoothNewton

_sample = eqx.filter_jit(lambda mixture, keys: jax.vmap(lambda k: mixture.sample(key=k))(keys))
X0 = np.array([0.1, 0.0, 0.0, 0.0])
KNOWN = np.array([1.0, 0.0])  # ego goal 1; the hidden slot is not read
SIGMA = 0.3  # likelihood noise std (raw units)
PRIOR = GoalMixture(
    weights=(1.0,), means=((0.2,),), stds=((0.5,),), names=("all",), box=((-3.0,), (3.0,))
)
SIZE = 100  # cells: width 0.06, a fifth of the posterior std


class _AffineModel(eqx.Module):
    """Stand-in for `GameObservationModel` with a 2-D hidden parameter and no game:
    y_hat = A theta + b, the "equilibrium" is theta itself, and the "solver" converges
    only from a warm start within `reach` (sup norm) of theta, or from zeros where
    `theta[0] <= cold`, and never within 1e-6 of `hole`; a failed solve returns NaN.
    So all solves converge only if all but the cold ones are warm-started from an
    already solved grid neighbour."""

    A: jax.Array
    b: jax.Array
    reach: float = eqx.field(static=True)
    cold: float = eqx.field(static=True, default=np.inf)
    hole: float = eqx.field(static=True, default=np.nan)

    @property
    def scenario(self):
        return SimpleNamespace(with_hidden=lambda known, hidden: hidden)

    @property
    def game(self):
        return SimpleNamespace(mcp_size=lambda dtype, params: params.shape[0])

    def predict(self, batch, theta):
        warm = batch.warm_starts[:, 0, 0]  # one parameter vector, one segment
        theta = theta[:, 0]
        cold = jnp.all(warm == 0, axis=1) & (theta[:, 0] <= self.cold)
        ok = cold | (jnp.max(jnp.abs(warm - theta), axis=1) <= self.reach)
        ok = ok & ~(jnp.abs(theta[:, 0] - self.hole) < 1e-6)
        z = jnp.where(ok[:, None], theta, jnp.nan)[:, None, None]
        y_hat = (theta @ self.A.T + self.b)[:, None]
        return SimpleNamespace(observations=y_hat, converged=ok[:, None], z=z)


def _observe(scenario, theta):
    """The noiseless observation by one solve, independent of the grid code."""
    sol = solve_game(scenario.game(), jnp.asarray(X0), scenario.with_hidden(KNOWN, theta))
    assert bool(sol.converged)
    return np.asarray(scenario.observe(jnp.concatenate(sol.states, -1)[1:]).ravel())


def _likelihood(scenario, k, sigma):
    """The observation model and its noise `sigma` (raw units) in every dimension."""
    return GameObservationModel(scenario, SemismoothNewton()), np.full(k, sigma)


@pytest.fixture(scope="module")
def line():
    """ToyLine's affine map y = a theta + b (exact from two solves), a likelihood, a
    noisy observation of theta = 0.3."""
    scenario = ToyLine()
    b = _observe(scenario, jnp.zeros(1))
    a = _observe(scenario, jnp.ones(1)) - b
    assert np.allclose(_observe(scenario, jnp.full(1, 0.37)), b + 0.37 * a, atol=1e-10)
    om, obs_std = _likelihood(scenario, len(a), SIGMA)
    y = 0.3 * a + b + SIGMA * np.random.default_rng(0).standard_normal(len(a))
    return scenario, a, b, om, obs_std, y


def _gaussian_posterior(A, b, y, sigma, m0, s0):
    """Closed form of N(m0, diag s0^2) prior, y ~ N(A theta + b, sigma^2 I)."""
    precision = A.T @ A / sigma**2 + np.diag(1 / np.asarray(s0) ** 2)
    cov = np.linalg.inv(precision)
    return cov @ (A.T @ (y - b) / sigma**2 + np.asarray(m0) / np.asarray(s0) ** 2), cov


def test_grid_points_are_cell_centres():
    points, volume = grid_points(((-1.0, 0.0), (1.0, 3.0)), (4, 3))
    assert points.shape == (12, 2) and np.isclose(volume, 0.5 * 1.0)
    assert np.allclose(points[:3], [[-0.75, 0.5], [-0.75, 1.5], [-0.75, 2.5]])  # column 0
    assert np.allclose(points[-1], [0.75, 2.5])
    line_points, width = grid_points(((0.0,), (2.0,)), 8)
    assert np.allclose(line_points[:, 0], 0.125 + 0.25 * np.arange(8)) and width == 0.25
    with pytest.raises(ValueError, match="1-D or 2-D box"):
        grid_points(((0.0, 0.0, 0.0), (1.0, 1.0, 1.0)), 4)


def test_grid_posterior_equals_the_gaussian_closed_form(line):
    """Linear-Gaussian: the posterior is N(mean, var) in closed form. The midpoint rule's
    error for a Gaussian is exponentially small, ~exp(-2 pi^2 (std / width)^2) ~ 1e-60
    here, and the box cuts at 17 posterior stds: the grid values agree to rounding and
    the solver's tolerance. The cell-wise constant density adds width^2 / 12 (Sheppard)."""
    scenario, a, b, om, obs_std, y = line
    windows = Windows(y[None], X0[None], KNOWN[None], [[0.3]], [0], [0])
    ref = reference_posteriors(om, obs_std, windows, PRIOR, size=SIZE, progress=False)
    points = ref.points
    closed = -0.5 * np.sum(((y - points * a - b) / SIGMA) ** 2, axis=1)
    assert ref.failed[0] == 0 and np.allclose(ref.log_likelihood[0], closed, rtol=1e-9)
    mean, cov = _gaussian_posterior(a[:, None], b, y, SIGMA, [0.2], [0.5])
    assert math.sqrt(cov[0, 0]) > 2.5 * 6 / SIZE and clamped_mass(PRIOR) < 2e-8
    post = ref.posterior(0)
    assert np.allclose(post.mean(), mean, atol=1e-9)
    assert np.allclose(post.covariance(within_cell=False), cov, rtol=1e-8)
    assert np.allclose(post.covariance(), cov + (6 / SIZE) ** 2 / 12, rtol=1e-8)


def test_failed_solves_are_minus_infinity_and_do_not_spoil_their_neighbours(line):
    """NaN grid points cannot be solved; the points after them in the warm-start chain
    still converge to the same equilibria."""
    scenario, a, b, om, obs_std, y = line
    points, _ = grid_points(PRIOR.box, SIZE)
    clean, failed = grid_log_likelihood(om, obs_std, y, X0, KNOWN, points, (SIZE,))
    broken = points.copy()
    broken[40:46] = np.nan  # two chunks' chains (members 10 and 11) break here
    ll, n_failed = grid_log_likelihood(om, obs_std, y, X0, KNOWN, broken, (SIZE,))
    assert failed == 0 and n_failed == 6
    assert np.all(ll[40:46] == -np.inf)
    keep = np.ones(SIZE, bool)
    keep[40:46] = False
    assert np.allclose(ll[keep], clean[keep], rtol=1e-9)


def test_two_dimensional_grid_equals_the_gaussian_closed_form():
    """2-D hidden parameter, y = A theta + b (a stand-in model: a second game compile
    would cost ~15 s): the grid posterior is the Gaussian closed form, and every solve
    converges only because each column is warm-started from the previous one. Widths
    0.2 against posterior stds >= 0.28: midpoint error ~exp(-2 pi^2 1.4^2) ~ 1e-17;
    the box cuts at >= 5 prior stds (mass ~1e-7)."""
    rng = np.random.default_rng(1)
    k, sigma, m0, s0 = 6, 0.8, (0.2, -0.1), (0.5, 0.5)
    A, b = rng.standard_normal((k, 2)), rng.standard_normal(k)
    obs_std = np.full(k, sigma)  # the likelihood's noise
    y = A @ np.array([0.4, 0.1]) + b + sigma * rng.standard_normal(k)
    prior = GoalMixture((1.0,), (m0,), (s0,), ("all",), ((-3.0, -3.0), (3.0, 3.0)))
    points, volume = grid_points(prior.box, (30, 30))
    # Cold starts only in the first column (centres at -2.9).
    model = _AffineModel(jnp.asarray(A), jnp.asarray(b), reach=0.201, cold=-2.8)
    ll, failed = grid_log_likelihood(model, obs_std, y, np.zeros(1), np.zeros(1), points, (30, 30))
    assert failed == 0
    lp = log_prior_density(prior, points)
    post = GridPosterior.from_log_likelihood(points, np.array([0.2, 0.2]), (30, 30), ll, lp)
    mean, cov = _gaussian_posterior(A, b, y, sigma, m0, s0)
    assert np.sqrt(np.linalg.eigvalsh(cov).min()) > 1.4 * 0.2
    assert np.allclose(post.mean(), mean, atol=1e-9)
    assert np.allclose(post.covariance(within_cell=False), cov, rtol=1e-8)
    centres, marginal = post.marginal(1)
    assert np.allclose(centres, -2.9 + 0.2 * np.arange(30)) and np.isclose(marginal.sum(), 1)
    assert np.isclose(marginal @ centres, mean[1], atol=1e-9)
    # A solver that cannot bridge one column: only the first (from zeros) converges.
    short = _AffineModel(jnp.asarray(A), jnp.asarray(b), reach=0.19, cold=-2.8)
    ll, failed = grid_log_likelihood(short, obs_std, y, np.zeros(1), np.zeros(1), points, (30, 30))
    assert failed == 900 - 30 and np.all(np.isfinite(ll[:30])) and np.all(ll[30:] == -np.inf)
    # 1-D: strided chunks (4 solves of 16, 14 padding slots); row c + 1 continues row c.
    assert np.array_equal(
        reference._solve_order((10,), 4), [[0, 3, 6, 9], [1, 4, 7, 10], [2, 5, 8, 10]]
    )  # 10 marks padding
    line_model = _AffineModel(jnp.asarray(A[:, :1]), jnp.asarray(b), reach=0.121)
    line_points, _ = grid_points(((-3.0,), (3.0,)), 50)
    args = (obs_std, y, np.zeros(1), np.zeros(1), line_points, (50,))
    ll, failed = grid_log_likelihood(line_model, *args, width=16)
    closed = -0.5 * np.sum(((y - line_points * A[:, 0] - b) / sigma) ** 2, axis=1)
    assert failed == 0 and np.allclose(ll, closed, rtol=1e-12)
    # A failed solve passes on its own warm start, not its (NaN) result: with a reach of
    # two cells the chain steps over the hole at cell 21.
    hole = float(line_points[21, 0])
    holed = _AffineModel(line_model.A, line_model.b, reach=0.241, hole=hole)
    ll, failed = grid_log_likelihood(holed, *args, width=16)
    assert failed == 1 and ll[21] == -np.inf
    assert np.allclose(np.delete(ll, 21), np.delete(closed, 21), rtol=1e-12)


def test_log_prior_density_and_clamped_mass():
    mixture = GoalMixture(
        weights=(0.3, 0.7),
        means=((-1.0, 0.0), (1.0, 0.5)),
        stds=((0.2, 0.3), (0.25, 0.6)),
        names=("west", "east"),
        box=((-3.0, -2.0), (3.0, 1.0)),
    )
    # Density at one point by hand.
    x = np.array([0.9, 0.2])
    by_hand = sum(
        w
        * np.prod(np.exp(-0.5 * ((x - np.array(m)) / s) ** 2) / (np.array(s) * np.sqrt(2 * np.pi)))
        for w, m, s in zip(mixture.weights, mixture.means, mixture.stds, strict=True)
    )
    assert np.isclose(float(log_prior_density(mixture, x[None])[0]), np.log(by_hand))
    # The density integrates to the unclamped mass; the rest sits on the boundary. (The
    # box cuts east's y-marginal mid-slope: midpoint error h^2 / 24 |f'| ~ 1e-5.)
    points, volume = grid_points(mixture.box, 120)
    inside = float(jnp.sum(jnp.exp(log_prior_density(mixture, points)))) * volume
    outside = clamped_mass(mixture)  # east's y: 0.5 + 0.6 * 0.83 std -> about 14%
    assert 0.1 < outside < 0.2 and np.isclose(inside, 1 - outside, atol=5e-5)
    keys = jax.random.split(jax.random.PRNGKey(0), 20_000)
    samples = np.asarray(_sample(mixture, keys))
    on_edge = np.mean(np.any((samples == mixture.box[0]) | (samples == mixture.box[1]), axis=1))
    assert abs(on_edge - outside) < 4 * math.sqrt(outside * (1 - outside) / len(samples))


def _gaussian_abs_mean(m, s):
    """E|Z| for Z ~ N(m, s^2)."""
    phi = NormalDist().cdf(-m / s)
    return s * math.sqrt(2 / math.pi) * math.exp(-(m**2) / (2 * s**2)) + m * (1 - 2 * phi)


def test_energy_distance_definition_and_closed_form():
    rng = np.random.default_rng(3)
    x, y = rng.standard_normal((7, 2)), rng.standard_normal((5, 2)) + 0.5
    dist = lambda a, b: np.linalg.norm(a[:, None] - b[None], axis=-1)  # noqa: E731
    dxy, dxx, dyy = dist(x, y).mean(), dist(x, x), dist(y, y)
    v = 2 * dxy - dxx.mean() - dyy.mean()
    u = 2 * dxy - dxx.sum() / (7 * 6) - dyy.sum() / (5 * 4)
    assert np.isclose(energy_distance(x, y, block=3), v, rtol=1e-12)
    assert np.isclose(energy_distance(x, y, unbiased=True, block=2), u, rtol=1e-12)
    # N(0, 1) against N(mu, 1): X - Y ~ N(-mu, 2), X - X' ~ N(0, 2). Quantile "samples"
    # (the (i + 1/2) / n quantiles) are empirical distributions close to the Gaussians,
    # whose V-statistic converges fast (error 5e-6 at n = 1000, ~1/n^2).
    n = 1000
    q = np.array([NormalDist().inv_cdf((i + 0.5) / n) for i in range(n)])
    for mu in (0.3, 1.0):
        exact = 2 * _gaussian_abs_mean(mu, math.sqrt(2)) - 2 * _gaussian_abs_mean(0, math.sqrt(2))
        assert abs(energy_distance(q, q + mu) - exact) < 3e-5, mu
    # Random samples of one distribution: the U-statistic is unbiased for 0 (its spread
    # is ~1e-3 at n = 1500, measured over 20 seeds), far below the mu = 0.3 value 0.05.
    a, b = rng.standard_normal((1500, 1)), rng.standard_normal((1500, 1))
    assert abs(energy_distance(a, b, unbiased=True)) < 0.005
    assert energy_distance(a, b) > 0 and energy_distance(a, b + 0.3) > 0.03


MIXTURE = GoalMixture(
    weights=(0.3, 0.7),
    means=((-1.0, 0.0), (1.0, 0.5)),
    stds=((0.15, 0.3), (0.15, 0.2)),
    names=("west", "east"),
    box=((-3.0, -2.0), (3.0, 3.0)),
)


def test_mode_mass_and_mixture_modes_recover_a_known_mixture():
    n = 4000
    keys = jax.random.split(jax.random.PRNGKey(1), n)
    samples = np.asarray(_sample(MIXTURE, keys))
    modes = mixture_modes(samples, MIXTURE)
    means, stds = np.array(MIXTURE.means), np.array(MIXTURE.stds)
    counts = modes.weights * n
    assert np.allclose(modes.weights, MIXTURE.weights, atol=4 * math.sqrt(0.21 / n))
    assert np.all(np.abs(modes.means - means) < 4 * stds / np.sqrt(counts)[:, None])
    assert np.all(np.abs(modes.stds - stds) < 4 * stds / np.sqrt(2 * counts)[:, None])
    assert mode_mass(samples, MIXTURE, "west") == mode_mass(samples, MIXTURE, 0)
    assert np.isclose(mode_mass(samples, MIXTURE, 1), modes.weights[1])
    with pytest.raises(ValueError, match="no component 'north'"):
        mode_mass(samples, MIXTURE, "north")
    # A flat likelihood leaves the prior: each mode's grid mass is its weight (the
    # components are 13 x-stds apart, and their mass outside the box is ~1e-11).
    points, _ = grid_points(MIXTURE.box, 60)
    widths = (np.array(MIXTURE.box[1]) - MIXTURE.box[0]) / 60
    flat = GridPosterior.from_log_likelihood(
        points, widths, (60, 60), np.zeros(len(points)), log_prior_density(MIXTURE, points)
    )
    assert np.isclose(mode_mass(flat, MIXTURE, "west"), 0.3, atol=1e-9)
    assert np.allclose(flat.mean(), np.array(MIXTURE.weights) @ means, atol=1e-9)


def test_sampling_reproduces_the_grid_posterior():
    rng = np.random.default_rng(4)
    shape = (12, 9)
    points, _ = grid_points(((-1.0, 0.0), (2.0, 1.8)), shape)
    widths = np.array([0.25, 0.2])
    post = GridPosterior.from_log_likelihood(
        points, widths, shape, 2.0 * rng.standard_normal(len(points)), np.zeros(len(points))
    )
    n = 40_000
    s = np.asarray(post.sample(n, key=jax.random.PRNGKey(5)))
    cells = np.asarray(post.cell_index(s))
    assert np.all(cells >= 0)  # every sample lies inside its grid
    freq = np.bincount(cells, minlength=len(points)) / n
    p = np.asarray(post.probabilities)
    assert np.all(np.abs(freq - p) <= 4.5 * np.sqrt(p * (1 - p) / n) + 1e-12)
    # Within-cell jitter: the sample covariance is the cell-wise constant density's.
    cov = np.asarray(post.covariance())
    assert np.all(np.abs(s.mean(0) - post.mean()) < 4 * np.sqrt(np.diag(cov) / n))
    assert np.allclose(np.cov(s.T), cov, rtol=0.03, atol=1e-3)
    mask = rng.random(len(points)) < 0.3
    m = float(post.mass(mask))
    assert abs(np.mean(mask[cells]) - m) < 4 * math.sqrt(m * (1 - m) / n)
    # The density integrates to one and is zero outside the grid.
    assert np.isclose(float(jnp.sum(jnp.exp(post.log_density(points)))) * 0.05, 1.0)
    assert float(post.log_density(np.array([[2.1, 0.5]]))[0]) == -np.inf
    assert int(post.cell_index(np.array([[2.0, 1.8]]))[0]) == len(points) - 1  # closed box


# ---- the cache ---------------------------------------------------------------------------
@pytest.fixture(scope="module")
def toy_windows(line):
    scenario, a, b, om, obs_std, y = line
    rng = np.random.default_rng(7)
    truth = rng.uniform(-0.8, 0.8, (5, 1))
    obs = truth * a + b + SIGMA * rng.standard_normal((5, len(a)))
    n = len(obs)
    return Windows(
        obs, np.tile(X0, (n, 1)), np.tile(KNOWN, (n, 1)), truth, np.arange(n), np.zeros(n, int)
    )


class _Interrupted(Exception):
    pass


class _Counting:
    def __init__(self, fail_at=None, check=None):
        self.calls, self.fail_at, self.check = 0, fail_at, check
        self.inner = reference.grid_log_likelihood

    def __call__(self, *args, **kwargs):
        self.calls += 1
        if self.check is not None:
            self.check(self.calls)
        if self.calls == self.fail_at:
            raise _Interrupted
        return self.inner(*args, **kwargs)


def _done(path):
    with np.load(path, allow_pickle=False) as f:
        return int(f["done"])


def test_cache_is_reused_refused_for_other_settings_and_resumed(
    line, toy_windows, tmp_path, monkeypatch
):
    scenario, a, b, om, obs_std, y = line
    kw = dict(size=SIZE, progress=False, save_every=2)
    plain = reference_posteriors(om, obs_std, toy_windows, PRIOR, **kw)
    closed = [
        _gaussian_posterior(a[:, None], b, y, SIGMA, [0.2], [0.5])[0]
        for y in toy_windows.observations
    ]
    assert np.allclose(plain.means(), closed, atol=1e-9)
    assert np.allclose(plain.posterior(3).mean(), closed[3], atol=1e-9)
    path = tmp_path / "ref.npz"

    counter = _Counting()
    monkeypatch.setattr(reference_cache, "grid_log_likelihood", counter)
    first = reference_posteriors(om, obs_std, toy_windows, PRIOR, cache=path, **kw)
    again = reference_posteriors(om, obs_std, toy_windows, PRIOR, cache=path, **kw)
    assert counter.calls == 5 and _done(path) == 5  # the reload solved nothing
    assert np.array_equal(first.log_likelihood, plain.log_likelihood)
    assert np.array_equal(again.log_likelihood, plain.log_likelihood)
    assert np.array_equal(again.failed, plain.failed)

    other_om = GameObservationModel(scenario, om.solver, segment=2)
    for args, what in [
        ((other_om, obs_std, toy_windows, PRIOR), "segment"),
        ((om, obs_std, toy_windows.take(np.arange(4)), PRIOR), "windows"),
        ((om, obs_std * 1.1, toy_windows, PRIOR), "noise"),
    ]:
        with pytest.raises(ReferenceCacheError, match=what):
            reference_posteriors(*args, cache=path, **kw)
    with pytest.raises(ReferenceCacheError, match="grid"):
        reference_posteriors(om, obs_std, toy_windows, PRIOR, cache=path, **{**kw, "size": 50})

    # Interrupted at the fourth window: the periodic save holds two, the save on the way
    # out three; the resumed run solves the last two and gives the same arrays.
    resumed = tmp_path / "resumed.npz"
    seen = []
    check = lambda calls: calls == 3 and seen.append(_done(resumed))  # noqa: E731
    monkeypatch.setattr(reference_cache, "grid_log_likelihood", _Counting(fail_at=4, check=check))
    with pytest.raises(_Interrupted):
        reference_posteriors(om, obs_std, toy_windows, PRIOR, cache=resumed, **kw)
    assert seen == [2] and _done(resumed) == 3
    counter = _Counting()
    monkeypatch.setattr(reference_cache, "grid_log_likelihood", counter)
    done = reference_posteriors(om, obs_std, toy_windows, PRIOR, cache=resumed, **kw)
    assert counter.calls == 2
    assert np.array_equal(done.log_likelihood, plain.log_likelihood)

    (tmp_path / "bad.npz").write_bytes(b"not a cache")
    with pytest.raises(ReferenceCacheError, match="unreadable"):
        reference_posteriors(om, obs_std, toy_windows, PRIOR, cache=tmp_path / "bad.npz", **kw)
