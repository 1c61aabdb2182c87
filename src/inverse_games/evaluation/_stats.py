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


def mcnemar_exact(b: int, c: int) -> float:
    """Exact two-sided McNemar test of two paired binary outcomes (e.g. two planners'
    collisions on the same trials): the `b` trials where only the first collides and
    the `c` where only the second does (the concordant trials carry no information).
    Under the null hypothesis of equal rates each discordant trial is a fair coin, so
    the p-value is `min(1, 2 P(X <= min(b, c)))` with `X ~ Binomial(b + c, 1/2)`
    (McNemar 1947, exact form); `1` without discordant trials."""
    if int(b) != b or int(c) != c or b < 0 or c < 0:
        raise ValueError(f"mcnemar_exact: b and c must be integers >= 0, got {b!r}, {c!r}")
    b, c = int(b), int(c)
    n = b + c
    if n == 0:
        return 1.0
    k = min(b, c)
    tail = sum(math.comb(n, i) for i in range(k + 1)) / 2**n
    return min(1.0, 2.0 * tail)


def paired_difference_interval(
    a: int, b: int, c: int, d: int, confidence: float = 0.95
) -> tuple[float, float, float]:
    """Confidence interval of the difference of two paired proportions,
    `p1 - p2 = (b - c) / n`, from the 2 x 2 table of `n = a + b + c + d` pairs:
    `a` both positive (both planners collide), `b` only the first, `c` only the second,
    `d` neither. Newcombe's hybrid score interval (Newcombe 1998, Stat. Med. 17:873,
    method 10): the Wilson intervals `(l1, u1)`, `(l2, u2)` of both rates, combined with
    the correlation `phi = (a d - b c) / sqrt((a+b)(c+d)(a+c)(b+d))` (0 if a margin is 0):

        lower = p1 - p2 - sqrt((p1 - l1)^2 - 2 phi (p1 - l1)(u2 - p2) + (u2 - p2)^2)
        upper = p1 - p2 + sqrt((u1 - p1)^2 - 2 phi (u1 - p1)(p2 - l2) + (p2 - l2)^2)

    It stays inside `[-1, 1]` and, unlike the Wald interval, is not degenerate when no
    trial is discordant or a rate is 0. Returns `(difference, lower, upper)`."""
    counts = (a, b, c, d)
    if any(int(x) != x or x < 0 for x in counts):
        raise ValueError(f"paired_difference_interval: counts must be integers >= 0, got {counts}")
    a, b, c, d = (int(x) for x in counts)
    n = a + b + c + d
    if n < 1:
        raise ValueError("paired_difference_interval: need at least one pair")
    p1, p2 = (a + b) / n, (a + c) / n
    l1, u1 = wilson_interval(a + b, n, confidence)
    l2, u2 = wilson_interval(a + c, n, confidence)
    margins = (a + b) * (c + d) * (a + c) * (b + d)
    phi = (a * d - b * c) / math.sqrt(margins) if margins > 0 else 0.0
    delta = math.sqrt(max(0.0, (p1 - l1) ** 2 - 2 * phi * (p1 - l1) * (u2 - p2) + (u2 - p2) ** 2))
    eps = math.sqrt(max(0.0, (u1 - p1) ** 2 - 2 * phi * (u1 - p1) * (p2 - l2) + (p2 - l2) ** 2))
    diff = p1 - p2
    return diff, max(-1.0, diff - delta), min(1.0, diff + eps)


def paired_comparison(first: Sequence[bool], second: Sequence[bool], confidence: float = 0.95):
    """Two paired binary outcome sequences (one entry per trial, same order), compared:
    `{"n", "rate_first", "rate_second", "only_first", "only_second", "difference",
    "ci": [lo, hi], "p"}` with the exact McNemar p-value (`mcnemar_exact`) and
    Newcombe's interval of `rate_first - rate_second` (`paired_difference_interval`)."""
    x = np.asarray(first, dtype=bool).ravel()
    y = np.asarray(second, dtype=bool).ravel()
    if x.shape != y.shape or x.size == 0:
        raise ValueError(
            f"paired_comparison: need two equally long, non-empty sequences, got {x.size} "
            f"and {y.size}"
        )
    a, b = int(np.sum(x & y)), int(np.sum(x & ~y))
    c, d = int(np.sum(~x & y)), int(np.sum(~x & ~y))
    diff, lo, hi = paired_difference_interval(a, b, c, d, confidence)
    return {
        "n": int(x.size),
        "rate_first": float(x.mean()),
        "rate_second": float(y.mean()),
        "only_first": b,
        "only_second": c,
        "difference": diff,
        "ci": [lo, hi],
        "p": mcnemar_exact(b, c),
    }
