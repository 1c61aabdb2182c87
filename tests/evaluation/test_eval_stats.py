"""Wilson interval and percentiles against hand-computed closed-form values."""

import math

import numpy as np
import pytest

from inverse_games.evaluation import percentile, wilson_interval

Z95 = 1.959963984540054  # standard normal 0.975 quantile
Z99 = 2.5758293035489004  # 0.995 quantile


@pytest.mark.parametrize(
    ("k", "n", "lo", "hi"),
    [
        # Textbook values (e.g. Newcombe 1998, Table I; Brown, Cai & DasGupta 2001).
        (0, 10, 0.0, 0.2775328),
        (5, 10, 0.2365931, 0.7634069),
        (3, 10, 0.1077912, 0.6032218),
        (10, 10, 0.7224672, 1.0),
    ],
)
def test_wilson_textbook_values(k, n, lo, hi):
    got = wilson_interval(k, n)
    assert got == pytest.approx((lo, hi), abs=5e-7)


def test_wilson_bounds_solve_the_score_equation():
    # Independent derivation: the Wilson bounds are the roots p of the score equation
    # (p_hat - p)^2 = z^2 p (1 - p) / n, a quadratic in p.
    for k, n in ((1, 129), (7, 40), (2, 3)):
        p_hat, zn = k / n, Z95**2 / n
        a, b, c = 1 + zn, -(2 * p_hat + zn), p_hat**2
        root = math.sqrt(b * b - 4 * a * c)
        expected = ((-b - root) / (2 * a), (-b + root) / (2 * a))
        assert wilson_interval(k, n) == pytest.approx(expected, rel=1e-12)


def test_wilson_zero_successes_upper_bound_closed_form():
    # At k = 0 the interval is [0, z^2 / (n + z^2)].
    for n in (1, 7, 100):
        lo, hi = wilson_interval(0, n)
        assert lo == 0.0
        assert hi == pytest.approx(Z95**2 / (n + Z95**2), rel=1e-12)
    _, hi99 = wilson_interval(0, 10, confidence=0.99)
    assert hi99 == pytest.approx(Z99**2 / (10 + Z99**2), rel=1e-12)


def test_wilson_symmetry_and_coverage_order():
    for n in (1, 9, 50):
        for k in range(n + 1):
            lo, hi = wilson_interval(k, n)
            lo2, hi2 = wilson_interval(n - k, n)
            assert (lo, hi) == pytest.approx((1 - hi2, 1 - lo2), abs=1e-12)
            assert 0.0 <= lo <= k / n <= hi <= 1.0
            wlo, whi = wilson_interval(k, n, confidence=0.99)
            assert wlo <= lo and whi >= hi


@pytest.mark.parametrize(
    ("k", "n", "confidence"),
    [(0, 0, 0.95), (3, 2, 0.95), (-1, 5, 0.95), (1.5, 4, 0.95), (1, 4, 1.0), (1, 4, 0.0)],
)
def test_wilson_rejects_bad_input(k, n, confidence):
    with pytest.raises(ValueError, match="wilson_interval"):
        wilson_interval(k, n, confidence)


def test_percentile_linear_interpolation_by_hand():
    v = np.arange(1.0, 11.0)  # 1..10: h = 9 q / 100
    assert percentile(v, 95) == pytest.approx(9.55)  # v[8] + 0.55 (v[9] - v[8])
    assert percentile(v, 5) == pytest.approx(1.45)
    assert percentile(v, 50) == pytest.approx(5.5)
    assert percentile([3.0, np.nan, 1.0], 50) == 2.0  # NaN ignored
    assert math.isnan(percentile([np.nan], 50))


def test_exact_mcnemar_matches_scipys_binomial_test():
    from scipy.stats import binomtest

    from inverse_games.evaluation._stats import mcnemar_exact

    for b, c in [(0, 0), (5, 0), (0, 7), (3, 9), (12, 11), (30, 14), (1, 40)]:
        expected = 1.0 if b + c == 0 else binomtest(b, b + c, 0.5).pvalue
        assert math.isclose(mcnemar_exact(b, c), expected, rel_tol=1e-12), (b, c)
    assert mcnemar_exact(4, 9) == mcnemar_exact(9, 4)
    with pytest.raises(ValueError, match="integers >= 0"):
        mcnemar_exact(-1, 3)


def test_paired_difference_interval_covers_the_true_difference():
    """Newcombe's interval: it holds the estimate, stays in [-1, 1], is the Wilson
    interval of p1 when the second outcome never occurs, and covers the true difference
    of correlated paired rates about 95% of the time (2000 simulated studies of 400
    pairs at p1 = 0.12, p2 = 0.05, strongly correlated; the binomial spread of the
    coverage is 0.005)."""
    from inverse_games.evaluation._stats import paired_comparison, paired_difference_interval

    diff, lo, hi = paired_difference_interval(10, 25, 5, 360)
    assert math.isclose(diff, 20 / 400) and lo < diff < hi and -1 <= lo and hi <= 1
    # Second outcome never positive: phi = 0 and p2 = l2 = 0, so the upper end is p1's
    # Wilson bound and the lower end p1 - sqrt((p1 - l1)^2 + u2^2).
    diff, lo, hi = paired_difference_interval(0, 12, 0, 88)
    (l1, u1), (_, u2) = wilson_interval(12, 100), wilson_interval(0, 100)
    assert diff == 0.12 and math.isclose(hi, u1, rel_tol=1e-12)
    assert math.isclose(lo, 0.12 - math.sqrt((0.12 - l1) ** 2 + u2**2), rel_tol=1e-12)
    # Nothing discordant, nothing positive: a non-degenerate interval around 0.
    diff, lo, hi = paired_difference_interval(0, 0, 0, 50)
    assert diff == 0 and lo < 0 < hi
    rng = np.random.default_rng(0)
    # Joint law of (x, y): P(both) = 0.04, P(x only) = 0.08, P(y only) = 0.01.
    probs = np.array([0.04, 0.08, 0.01, 0.87])
    covered = 0
    for _ in range(2000):
        a, b, c, d = rng.multinomial(400, probs)
        _, lo, hi = paired_difference_interval(a, b, c, d)
        covered += lo <= 0.07 <= hi
    assert 0.93 <= covered / 2000 <= 0.97, covered / 2000
    x = np.array([1, 1, 0, 0, 1, 0], bool)
    y = np.array([1, 0, 0, 1, 0, 0], bool)
    out = paired_comparison(x, y)
    assert (out["only_first"], out["only_second"], out["n"]) == (2, 1, 6)
    assert math.isclose(out["difference"], 1 / 6) and out["p"] == 1.0
    with pytest.raises(ValueError, match="equally long"):
        paired_comparison(x, y[:3])
