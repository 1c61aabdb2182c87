"""The game-informed observation model and the negative ELBO (paper eq. (elbo)).

For a batch of windows with raw observations `y`, initial states `x0` and known
parameters (the ego's goal or desired speed), one reparameterised sample per window:

    (m, s) = encoder(y),   z = m + s * eps,   theta = decoder(z),
    params = scenario.with_hidden(known, theta),
    y_hat  = observe(solve_game(x0, params)),                 (the game solver)
    -ELBO  = 0.5 * sum(((y - y_hat) / std_train)^2 / v) + KL(q(z | y) || N(0, I)),

with `v` the likelihood variance in normalised units (0.5 by default: the authors' loss,
the plain sum of squared z-normalised errors). The constant `0.5 * sum(log(2 pi v
std_train^2))` of the Gaussian log-density is left out (reported values are the negative
ELBO up to that constant). Gradients reach the decoder through the equilibrium by the
implicit function theorem (`solve_games`' custom JVP); windows whose solve did not
converge are masked out of the loss (and counted).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, PRNGKeyArray

from ..games import TrajectoryGame, solve_games
from ..scenarios import AbstractScenario
from ..solver import SemismoothNewton
from ._model import StructuredVAE, gaussian_kl


class Batch(eqx.Module):
    """One minibatch of windows (leading axis `B`).

    Attributes:
        observations: `(B, k)` raw observation windows.
        initial_states: `(B, nx)` joint state each window's game starts from.
        known: `(B, P)` the episodes' flat game parameters; only their known part is used.
        warm_starts: `(B, n_z)` solver starting points (zeros, or each window's last
            equilibrium).
        valid: `(B,)` False for padding rows.
    """

    observations: Float[Array, "B k"]
    initial_states: Float[Array, "B nx"]
    known: Float[Array, "B P"]
    warm_starts: Float[Array, "B nz"]
    valid: Bool[Array, " B"]


class GameObservationModel(eqx.Module):
    """`theta -> y_hat`: solve the scenario's game from a window's initial state with the
    hidden parameters `theta` and observe the predicted trajectory (states 1..T, as the
    dataset's windows). `inv_variance` is `1 / v` per normalised observation dimension."""

    scenario: AbstractScenario
    solver: SemismoothNewton
    inv_variance: Float[Array, " k"]

    @property
    def game(self) -> TrajectoryGame:
        return self.scenario.game()

    def predict(self, batch: Batch, theta: Float[Array, "B d"]):
        """Predicted raw observations `(B, k)` and the batched `GameSolution`."""
        params = jax.vmap(self.scenario.with_hidden)(batch.known, theta)
        sol = solve_games(
            self.game,
            batch.initial_states,
            params,
            warm_starts=batch.warm_starts,
            solver=self.solver,
            accept=self.scenario.admissible,
        )
        states = jnp.concatenate(sol.states, axis=-1)[:, 1:]  # (B, T, nx): x_1 .. x_T
        y_hat = jax.vmap(self.scenario.observe)(states).reshape(states.shape[0], -1)
        return y_hat, sol


class LossTerms(eqx.Module):
    """Per-window terms of a batch's negative ELBO and the solver's report."""

    reconstruction: Float[Array, " B"]
    kl: Float[Array, " B"]
    used: Bool[Array, " B"]
    converged: Bool[Array, " B"]
    iterations: Array
    z: Float[Array, "B nz"]


def negative_elbo(
    model: StructuredVAE,
    batch: Batch,
    observation_model: GameObservationModel,
    *,
    key: PRNGKeyArray,
    kl_weight: float = 1.0,
) -> tuple[Float[Array, ""], LossTerms]:
    """Mean negative ELBO over the windows whose solve converged (one reparameterised
    sample each), and the per-window terms. Differentiable in `model`."""
    y = batch.observations
    mean, std = jax.vmap(model.encode)(y)
    eps = jax.random.normal(key, mean.shape, dtype=mean.dtype)
    theta = jax.vmap(model.decode)(mean + std * eps)
    y_hat, sol = observation_model.predict(batch, theta)
    used = sol.converged & batch.valid
    # Normalised error; zeroed where unused so that no NaN of a failed solve can leak
    # into the gradient through the masked branch.
    r = jnp.where(used[:, None], (y - y_hat) / model.obs_std, 0.0)
    recon = 0.5 * jnp.sum(r**2 * observation_model.inv_variance, axis=1)
    kl = jax.vmap(gaussian_kl)(mean, std)
    per_window = jnp.where(used, recon + kl_weight * kl, 0.0)
    loss = jnp.sum(per_window) / jnp.maximum(jnp.sum(used), 1)
    terms = LossTerms(
        reconstruction=recon,
        kl=kl,
        used=used,
        converged=sol.converged,
        iterations=sol.iterations,
        z=jax.lax.stop_gradient(sol.mcp.z),
    )
    return loss, terms
