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
