"""The game-informed observation model: `theta -> y_hat` through the game solver.

For a window with raw observations `y`, the true states its segments start from and the
known parameters (the ego's goal or desired speed), a hidden parameter vector `theta`
predicts

    params = scenario.with_hidden(known, theta),
    y_hat  = observe(solve_game(x_anchor, params)) per segment,          (the game solver)

and the likelihood is Gaussian around `y_hat` (`gaussian_nll`), with the model's
observation noise per dimension (`StructuredVAE.noise_std`, in the observation's units).

Why segments. The data are receding-horizon play: at every step each agent solves the
game from the present state and applies the first control. The paper's model predicts a
window by *one* open-loop solve from its first state (`segment=None`), which is not how
the data were made: with the true goal the prediction misses late windows by a median
0.0077 (raw units, intersection), an error along directions the data barely pin, so the
best-fitting goal drifts towards the goal box's edges. `segment=a` restarts the
prediction every `a` steps from the true state there (teacher forcing): each segment is
the agents' plan from that state, executed for `a` steps. `a = 1` is the one-step-ahead
model, exact for receding-horizon data; `a = 5` misses by 3e-4 at the median for a third
of its cost (bench/vae.py measures both).

Gradients reach `theta` through the equilibria by the implicit function theorem
(`solve_games`' custom JVP).
"""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from ...games import TrajectoryGame, solve_games
from ...scenarios import AbstractScenario
from ...solver import SemismoothNewton
from ._config import TrainConfig, VAEConfig


class Batch(eqx.Module):
    """One minibatch of windows (leading axis `B`).

    Attributes:
        observations: `(B, k)` raw observation windows.
        initial_states: `(B, S, nx)` the true joint state each of the window's `S`
            segments starts from (`S = 1`: the window's initial state).
        known: `(B, P)` the episodes' flat game parameters; only their known part is used.
        warm_starts: `(B, K, S, n_z)` solver starting points of the `K` predictions of
            each window (one per latent component) and its segments (zeros, or the last
            equilibrium found there).
        valid: `(B,)` False for padding rows.
    """

    observations: Float[Array, "B k"]
    initial_states: Float[Array, "B S nx"]
    known: Float[Array, "B P"]
    warm_starts: Float[Array, "B K S nz"]
    valid: Bool[Array, " B"]


class Prediction(eqx.Module):
    """What `GameObservationModel.predict` returns for `K` parameter vectors of each of
    `B` windows.

    Attributes:
        observations: `(B, K, k)` predicted raw observations.
        converged: `(B, K)` every segment's solve converged.
        iterations: `(B, K)` Newton iterations, summed over the segments.
        z: `(B, K, S, n_z)` the segments' MCP solutions (warm starts for the next visit).
    """

    observations: Float[Array, "B K k"]
    converged: Bool[Array, "B K"]
    iterations: Int[Array, "B K"]
    z: Float[Array, "B K S nz"]


class GameObservationModel(eqx.Module):
    """`theta -> y_hat`: the observation a window would show if the opponent's hidden
    parameters were `theta`.

    Attributes:
        scenario: the scenario (its game, `with_hidden`, `observe`).
        solver: options of the solves.
        segment: steps per open-loop segment. `None` (the paper's model): one solve from
            the window's initial state predicts all of it. `a`: the window is cut into
            `ceil(W / a)` segments, each predicted by a solve from the true state at its
            start (`Batch.initial_states[:, s]`), of which the first `a` states are used;
            `1` is the one-step-ahead model of receding-horizon play.
        devices: the batch's solves are split over these devices (`solve_games`);
            `None`: one device. Sharded solves equal unsharded ones to rounding (about
            1e-15 in the controls and the gradients, measured), not bit for bit.
    """

    scenario: AbstractScenario
    solver: SemismoothNewton
    segment: int | None = eqx.field(default=None, static=True)
    devices: tuple | None = eqx.field(default=None, static=True)

    def __check_init__(self):
        if self.segment is not None and (
            not isinstance(self.segment, int) or isinstance(self.segment, bool) or self.segment < 1
        ):
            raise ValueError(
                f"GameObservationModel: segment must be None or an integer >= 1, got "
                f"{self.segment!r}"
            )

    @property
    def game(self) -> TrajectoryGame:
        return self.scenario.game()

    def segments(self, window: int) -> int:
        """Number of segments `S` of a window of `window` steps."""
        if self.segment is None or self.segment >= window:
            return 1
        return math.ceil(window / self.segment)

    def predict(self, batch: Batch, theta: Float[Array, "B K d"]) -> Prediction:
        """Predicted raw observations of the batch's windows under each of the `K`
        parameter vectors `theta[:, j]` `(B, K, d)` (all `B K S` solves in one batch)."""
        b, n_seg, nx = batch.initial_states.shape
        n_k = theta.shape[1]
        window = self.scenario.horizon
        if n_seg != self.segments(window):
            raise ValueError(
                f"predict: the batch has {n_seg} segment start(s) per window, segments of "
                f"{self.segment} steps over a window of {window} need {self.segments(window)}"
            )
        if batch.warm_starts.shape[:3] != (b, n_k, n_seg):
            raise ValueError(
                f"predict: warm starts {batch.warm_starts.shape} for {b} windows, {n_k} "
                f"parameter vectors each and {n_seg} segments"
            )
        steps = window if n_seg == 1 else self.segment
        known = jnp.repeat(batch.known, n_k, axis=0)
        params = jax.vmap(self.scenario.with_hidden)(known, theta.reshape(b * n_k, -1))
        params = jax.tree_util.tree_map(lambda p: jnp.repeat(p, n_seg, axis=0), params)
        x0 = jnp.broadcast_to(batch.initial_states[:, None], (b, n_k, n_seg, nx))
        sol = solve_games(
            self.game,
            x0.reshape(b * n_k * n_seg, nx),
            params,
            warm_starts=batch.warm_starts.reshape(b * n_k * n_seg, -1),
            solver=self.solver,
            accept=self.scenario.admissible,
            devices=self.devices,
        )
        # Segment s predicts x_{s a + 1} .. x_{s a + a}: states 1..a of its plan.
        states = jnp.concatenate(sol.states, axis=-1)[:, 1 : 1 + steps]
        states = states.reshape(b * n_k, n_seg * steps, -1)[:, :window]
        y_hat = jax.vmap(self.scenario.observe)(states).reshape(b, n_k, -1)
        return Prediction(
            observations=y_hat,
            converged=jnp.all(sol.converged.reshape(b, n_k, n_seg), axis=2),
            iterations=jnp.sum(sol.iterations.reshape(b, n_k, n_seg), axis=2),
            z=sol.mcp.z.reshape(b, n_k, n_seg, -1),
        )


def gaussian_nll(
    y: Float[Array, "B k"], y_hat: Float[Array, "B k"], noise: Float[Array, " k"]
) -> Float[Array, " B"]:
    """`0.5 sum(((y - y_hat) / noise)^2) + sum(log noise)` per row: the Gaussian negative
    log-likelihood of `y` `(B, k)` around `y_hat` with standard deviations `noise` `(k,)`,
    up to `0.5 k log(2 pi)`."""
    return 0.5 * jnp.sum(((y - y_hat) / noise) ** 2, axis=1) + jnp.sum(jnp.log(noise))


def observation_model(
    scenario: AbstractScenario, model_config: VAEConfig, train_config: TrainConfig, devices=None
) -> GameObservationModel:
    """The likelihood of a run (`TrainedRun.observation_model`): its segments
    (`VAEConfig.prediction_segment`), solved with its training budget
    (`TrainConfig.solver_max_iterations`, `solver_atol`), split over `devices` (`None`: the
    default device)."""
    solver = SemismoothNewton(
        max_iterations=train_config.solver_max_iterations, atol=train_config.solver_atol
    )
    return GameObservationModel(
        scenario, solver, segment=model_config.prediction_segment, devices=devices
    )
