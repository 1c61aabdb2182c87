"""A Gaussian mixture fitted to noisy estimates with known covariances (extreme
deconvolution, Bovy, Hogg and Roweis 2011).

Why. Each episode's estimate `w_e = theta_e + noise_e` (`fit_episodes`) is the true
hidden parameter plus an error of known covariance `S_e`, wide along the directions an
episode pins badly. A mixture fitted to the `w_e` alone would be the prior widened by
those errors; deconvolution fits the prior itself: `w_e ~ sum_k a_k N(m_k, V_k + S_e)`,
by EM with the latent `theta_e`:

    E: r_ek ∝ a_k N(w_e | m_k, T_ek),  T_ek = V_k + S_e,
       b_ek = m_k + V_k T_ek^-1 (w_e - m_k),  B_ek = V_k - V_k T_ek^-1 V_k;
    M: a_k = mean_e r_ek,  m_k = sum_e r_ek b_ek / sum_e r_ek,
       V_k = diag(sum_e r_ek ((b_ek - m_k)(b_ek - m_k)^T + B_ek) / sum_e r_ek).

The covariances are diagonal (the form of the model's latent prior,
`StructuredVAE.prior_gaussians`); for a diagonal `V_k` the M-step above is exact.
"""

from __future__ import annotations

import dataclasses

import numpy as np


def kmeans(x: np.ndarray, k: int, rng: np.random.Generator, iters: int = 50) -> np.ndarray:
    """`(k, d)` k-means centres of the rows of `x`: a farthest-point start from a random
    row, then Lloyd's iterations."""
    # Farthest-point start (deterministic given rng), then Lloyd.
    centres = [x[rng.integers(len(x))]]
    for _ in range(1, k):
        d2 = np.min(((x[:, None] - np.asarray(centres)[None]) ** 2).sum(-1), axis=1)
        centres.append(x[np.argmax(d2)])
    centres = np.asarray(centres, np.float64)
    for _ in range(iters):
        label = np.argmin(((x[:, None] - centres[None]) ** 2).sum(-1), axis=1)
        new = np.array(
            [x[label == j].mean(0) if np.any(label == j) else centres[j] for j in range(k)]
        )
        if np.allclose(new, centres):
            break
        centres = new
    return centres


@dataclasses.dataclass(frozen=True)
class Deconvolution:
    """A Gaussian mixture with diagonal covariances fitted by `deconvolve`.

    Attributes:
        weights: `(K,)` mixture weights.
        means: `(K, d)` component means, ordered by their first coordinate, descending.
        stds: `(K, d)` component standard deviations (of the prior, the estimates' errors
            removed).
        log_likelihood: mean log-likelihood per estimate at the fit.
        iterations: EM iterations run.
        converged: the log-likelihood changed by less than `tol` in the last one.
    """

    weights: np.ndarray
    means: np.ndarray
    stds: np.ndarray
    log_likelihood: float
    iterations: int
    converged: bool


def deconvolve(
    estimates: np.ndarray,
    covariances: np.ndarray,
    components: int,
    *,
    iterations: int = 500,
    tol: float = 1e-9,
    min_var: float = 1e-10,
    seed: int = 0,
) -> Deconvolution:
    """A `components`-Gaussian mixture with diagonal covariances fitted to `estimates`
    `(E, d)` with error covariances `covariances` `(E, d, d)` (module docstring), by EM
    started from k-means on the estimates."""
    w = np.asarray(estimates, np.float64)
    s = np.asarray(covariances, np.float64)
    if w.ndim != 2 or s.shape != (len(w), w.shape[1], w.shape[1]):
        raise ValueError(
            f"deconvolve: estimates (E, d) and covariances (E, d, d), got {w.shape}, {s.shape}"
        )
    if not (np.all(np.isfinite(w)) and np.all(np.isfinite(s))):
        raise ValueError("deconvolve: estimates or covariances hold NaN or infinite values")
    if (
        isinstance(components, bool)
        or not isinstance(components, int)
        or not 1 <= components <= len(w)
    ):
        raise ValueError(f"deconvolve: components must be in 1..{len(w)}, got {components!r}")
    n, d = w.shape
    k = components
    rng = np.random.default_rng(seed)
    means = kmeans(w, k, rng)
    label = np.argmin(((w[:, None] - means[None]) ** 2).sum(-1), axis=1)
    var = np.array([w[label == j].var(0) if np.sum(label == j) > 1 else w.var(0) for j in range(k)])
    var = np.maximum(var, min_var)
    weights = np.full(k, 1.0 / k)
    previous = -np.inf
    converged = False
    done = 0
    for _ in range(iterations):
        done += 1
        v = var[:, :, None] * np.eye(d)  # (K, d, d)
        t = v[None] + s[:, None]  # (E, K, d, d)
        t_inv = np.linalg.inv(t)
        diff = w[:, None] - means[None]  # (E, K, d)
        maha = np.einsum("nki,nkij,nkj->nk", diff, t_inv, diff)
        _, logdet = np.linalg.slogdet(t)
        log_p = np.log(weights)[None] - 0.5 * (maha + logdet + d * np.log(2 * np.pi))
        top = log_p.max(1, keepdims=True)
        log_norm = top[:, 0] + np.log(np.exp(log_p - top).sum(1))
        r = np.exp(log_p - log_norm[:, None])  # (E, K) responsibilities
        gain = np.einsum("kij,nkjl->nkil", v, t_inv)  # V T^-1
        b = means[None] + np.einsum("nkij,nkj->nki", gain, diff)
        big_b = v[None] - np.einsum("nkij,kjl->nkil", gain, v)
        total = np.maximum(r.sum(0), 1e-300)
        weights = total / n
        means = np.einsum("nk,nki->ki", r, b) / total[:, None]
        dev = b - means[None]
        second = np.einsum("nk,nki->ki", r, dev**2 + np.einsum("nkii->nki", big_b))
        var = np.maximum(second / total[:, None], min_var)
        ll = float(np.mean(log_norm))
        if abs(ll - previous) < tol:
            converged = True
            break
        previous = ll
    order = np.argsort(-means[:, 0])
    return Deconvolution(weights[order], means[order], np.sqrt(var[order]), ll, done, converged)
