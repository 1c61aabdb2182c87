"""Small statistics of the Monte Carlo study: binomial confidence intervals and
percentiles, in closed form with the standard library and numpy only."""

from __future__ import annotations

import math
import statistics
from collections.abc import Sequence

import numpy as np
from jaxtyping import Float


def wilson_interval(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion (e.g. a collision rate).

    With `p = k / n` and `z` the standard normal `(1 + confidence) / 2` quantile,

        centre = (p + z^2 / (2 n)) / (1 + z^2 / n)
        half   = z / (1 + z^2 / n) * sqrt(p (1 - p) / n + z^2 / (4 n^2))

    and the interval is `[centre - half, centre + half]` (Wilson 1927; Agresti & Coull
    1998). Unlike the normal approximation `p +- z sqrt(p (1 - p) / n)` it stays inside
    `[0, 1]` and is not degenerate at `k = 0` (a rate of 0 collisions in `n` trials still
    gets an upper bound, `z^2 / (n + z^2)`), which matters for the paper's 0.0% rates.

    Args:
        k: number of successes (collisions), `0 <= k <= n`.
        n: number of trials, `n >= 1`.
        confidence: two-sided coverage level in `(0, 1)`.

    Returns:
        `(lo, hi)`, proportions in `[0, 1]`.

    Raises:
        ValueError: for `n < 1` (no trials carry no information about the rate: asking
            for an interval is a bug in the caller, not a `(0, 1)` answer), `k` outside
            `[0, n]`, non-integer counts or a confidence outside `(0, 1)`.
    """
    if int(k) != k or int(n) != n:
        raise ValueError(f"wilson_interval: k and n must be integers, got k={k!r}, n={n!r}")
    k, n = int(k), int(n)
    if n < 1:
        raise ValueError(f"wilson_interval: need n >= 1 trials, got n={n}")
    if not 0 <= k <= n:
        raise ValueError(f"wilson_interval: need 0 <= k <= n, got k={k}, n={n}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"wilson_interval: confidence must lie in (0, 1), got {confidence}")
    z = statistics.NormalDist().inv_cdf(0.5 + confidence / 2)
    p = k / n
    z2n = z * z / n
    centre = (p + z2n / 2) / (1 + z2n)
    half = z / (1 + z2n) * math.sqrt(p * (1 - p) / n + z2n / (4 * n))
    # At k = 0 (k = n) the lower (upper) end is 0 (1) exactly; rounding could put it a
    # hair outside [0, 1].
    lo = 0.0 if k == 0 else max(0.0, centre - half)
    hi = 1.0 if k == n else min(1.0, centre + half)
    return lo, hi


def percentile(values: Float[np.ndarray, " n"] | Sequence[float], q: float) -> float:
    """The `q`-th percentile (`0 <= q <= 100`) of the non-NaN `values`, by linear
    interpolation between order statistics (numpy's default, Hyndman & Fan type 7):
    with the sorted values `v_0 <= ... <= v_{m-1}` and `h = (m - 1) q / 100`, it is
    `v_floor(h) + (h - floor(h)) (v_floor(h)+1 - v_floor(h))`. NaN when no value is left
    (a missing column, or a relative cost without a ground-truth run)."""
    v = np.asarray(values, dtype=np.float64).ravel()
    v = v[~np.isnan(v)]
    if v.size == 0:
        return math.nan
    return float(np.percentile(v, q))


def median(values: Float[np.ndarray, " n"] | Sequence[float]) -> float:
    """The 50th `percentile` (NaN-ignoring; NaN if nothing is left)."""
    return percentile(values, 50.0)


def mean(values: Float[np.ndarray, " n"] | Sequence[float]) -> float:
    """Mean of the non-NaN `values` (NaN if nothing is left)."""
    v = np.asarray(values, dtype=np.float64).ravel()
    v = v[~np.isnan(v)]
    return float(v.mean()) if v.size else math.nan
