"""Vehicles that track their plans through PID controllers, as in a driving simulator.

In the paper's CARLA study the game's plans were not applied as they are: each vehicle
followed its planned trajectory with PID speed and steering controllers, on a vehicle
whose actuators respond with a delay and within limits. The observations then carry
tracking error: what the belief sees is not exactly what any game predicts.
`PIDTracking` is that layer for `simulate(..., tracking=PIDTracking())`.

Per player and simulation step `dt`, the plan's first control `(a, delta)` and the
state it predicts, `x_ref = f(x, u)`, are the references. The controller runs
`substeps` times within the step, on a kinematic bicycle (the game's own wheelbase):

- speed: `a_cmd = a + k_p e_v + k_i int e_v` with `e_v` the speed the plan has reached
  at the substep's start (linear in time from `v` to `v_ref`) minus the speed;
- steering: `delta_cmd = delta + k_h wrap(theta_ref(t) - theta)`, the heading likewise;
- both clipped to the game's control bounds; the actuators follow the commands as
  first-order lags (`accel_time`, `steer_time`, seconds), the steering at most
  `steer_rate` rad/s; the speed is held within the game's speed bounds (a governor: a
  state the game calls infeasible would fail the next solve).

The actuators' states and the speed integral carry over from step to step. With one
substep, `accel_time = steer_time = 0` and an unlimited `steer_rate` the vehicle executes
the plan's control exactly (the errors are zero at a step's start), which tests check.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ..games import Bicycle, TrajectoryGame


class PIDTracking(eqx.Module):
    """PID tracking of the plans on a lagging, saturating bicycle (module docstring).

    Attributes:
        speed_gains: `(k_p, k_i)` of the speed loop (1/s, 1/s^2).
        heading_gain: `k_h`, steering per radian of heading error.
        accel_time, steer_time: the actuators' time constants (s); 0 responds at once.
        steer_rate: the steering's rate limit (rad/s).
        substeps: controller and integration steps per simulation step.
    """

    speed_gains: tuple[float, float] = (4.0, 2.0)
    heading_gain: float = 1.5
    accel_time: float = 0.3
    steer_time: float = 0.15
    steer_rate: float = 3.0
    substeps: int = eqx.field(default=5, static=True)

    def __check_init__(self):
        kp, ki = self.speed_gains
        if not (kp >= 0 and ki >= 0 and self.heading_gain >= 0):
            raise ValueError(
                f"PIDTracking: gains must be >= 0, got {self.speed_gains}, {self.heading_gain}"
            )
        if not (self.accel_time >= 0 and self.steer_time >= 0 and self.steer_rate > 0):
            raise ValueError(
                "PIDTracking: accel_time and steer_time must be >= 0 and steer_rate > 0, got "
                f"{self.accel_time}, {self.steer_time}, {self.steer_rate}"
            )
        if not (isinstance(self.substeps, int) and self.substeps >= 1):
            raise ValueError(f"PIDTracking: substeps must be an integer >= 1: {self.substeps!r}")

    def init(self, game: TrajectoryGame, n_episodes: int, dtype) -> Float[Array, "E N 3"]:
        """The controllers' state of every player: actuators `(a, delta)` at rest and the
        speed integral at zero, `(E, N, 3)`; checks that every player is a bicycle."""
        for i, player in enumerate(game.players):
            if not isinstance(player.dynamics, Bicycle):
                raise ValueError(
                    f"PIDTracking: player {i}'s dynamics are {type(player.dynamics).__name__}; "
                    "the tracking controllers drive kinematic bicycles (Bicycle)"
                )
        return jnp.zeros((n_episodes, game.n_players, 3), dtype)

    def step(
        self,
        game: TrajectoryGame,
        x: Float[Array, "E nx"],
        u: Float[Array, "E nu"],
        memory: Float[Array, "E N 3"],
    ) -> tuple[Float[Array, "E nx"], Float[Array, "E N 3"], Float[Array, " E"]]:
        """The joint states after one step of tracking the joint controls `u` from `x`,
        the controllers' new state, and the tracking error: the largest distance of a
        vehicle's position from where its control would have put it."""
        n = jnp.shape(x)[0] if jnp.ndim(x) == 2 else None
        want = {"x": (n, game.state_dim), "u": (n, sum(game.control_dims)),
                "memory": (n, game.n_players, 3)}  # fmt: skip
        for name, value in (("x", x), ("u", u), ("memory", memory)):
            if n is None or jnp.shape(value) != want[name]:
                raise ValueError(
                    f"PIDTracking.step: {name} has shape {jnp.shape(value)}, expected "
                    f"{want[name]} (E episodes of the game's joint state and controls)"
                )
        return _step(self, game, x, u, memory)


@eqx.filter_jit
def _step(tracking, game, x, u, memory):
    def one(x, u, memory):
        xs = game.split_state(x)
        us = jnp.split(u, np.cumsum(game.control_dims)[:-1])
        out = [
            _track(tracking, p, x_i, u_i, m_i)
            for p, x_i, u_i, m_i in zip(game.players, xs, us, memory, strict=True)
        ]
        gap = jnp.max(jnp.stack([o[2] for o in out]))
        return jnp.concatenate([o[0] for o in out]), jnp.stack([o[1] for o in out]), gap

    return jax.vmap(one)(x, u, memory)


def _track(tracking: PIDTracking, player, x, u, memory):
    dyn = player.dynamics
    n = tracking.substeps
    h = dyn.dt / n
    sub = Bicycle(dt=h, wheelbase=dyn.wheelbase, integration=dyn.integration)
    ref = dyn(x, u)  # where the plan puts the vehicle at the end of the step
    (u_lo, u_hi), (x_lo, x_hi) = player.control_bounds, player.state_bounds
    u_lo, u_hi = jnp.asarray(u_lo, x.dtype), jnp.asarray(u_hi, x.dtype)
    kp, ki = tracking.speed_gains

    def lag(tau):  # the share of the gap an actuator closes in one substep (1: at once)
        tau = jnp.asarray(tau, x.dtype)
        return jnp.where(tau > 0, -jnp.expm1(-h / jnp.where(tau > 0, tau, 1.0)), 1.0)

    accel_share, steer_share = lag(tracking.accel_time), lag(tracking.steer_time)

    def substep(carry, k):
        state, act, integral = carry
        frac = k / n  # the plan's progress at the start of this substep
        e_v = x[2] + frac * (ref[2] - x[2]) - state[2]
        e_h = _wrap(x[3] + frac * _wrap(ref[3] - x[3]) - state[3])
        integral = integral + e_v * h
        cmd = jnp.stack([u[0] + kp * e_v + ki * integral, u[1] + tracking.heading_gain * e_h])
        cmd = jnp.clip(cmd, u_lo, u_hi)
        accel = act[0] + accel_share * (cmd[0] - act[0])
        steer = act[1] + jnp.clip(
            steer_share * (cmd[1] - act[1]),
            -tracking.steer_rate * h,
            tracking.steer_rate * h,
        )
        act = jnp.clip(jnp.stack([accel, steer]), u_lo, u_hi)
        state = sub(state, act)
        state = state.at[2].set(jnp.clip(state[2], x_lo[2], x_hi[2]))
        return (state, act, integral), None

    init = (x, memory[:2], memory[2])
    (state, act, integral), _ = jax.lax.scan(substep, init, jnp.arange(n, dtype=x.dtype))
    gap = jnp.linalg.norm(state[:2] - ref[:2])
    return state, jnp.concatenate([act, integral[None]]), gap


def _wrap(angle):
    return (angle + jnp.pi) % (2 * jnp.pi) - jnp.pi
