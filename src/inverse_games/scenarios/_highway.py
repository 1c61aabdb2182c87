"""The highway of the paper's auxiliary study: two cars in one lane.

Player 0 (ego) drives in front, player 1 behind; both are 1-D double integrators
(position and speed along the lane, acceleration control) that track a desired speed.
Only the rear car is responsible for keeping its distance (a private constraint
`p_front - p_rear >= min_gap`), so when it wants to go faster than the car in front its
desired speed is hidden behind the front car's: the case where the posterior should stay
broad. The rear car's desired speed is the hidden parameter; the ego's is known.

The paper gives the speed distributions (ego desired speed uniform in [0, 20] m/s, rear
desired speed a mixture of unit-variance Gaussians at 30% and 70% of the top speed, so
the top speed is 20 m/s) and the observation (15 steps of both speeds). The rest is ours
and documented here: time step 0.3 s, |acceleration| <= 5 m/s^2, speeds in [0, 20] m/s,
minimum gap 5 m, cost `(v - v_desired)^2 + 0.1 a^2` per step, horizon 15 (4.5 s), 76
steps per episode, both cars starting at their desired speeds with a gap large enough to
brake. The time step matters: with 0.1 s the 1.5 s horizon is shorter than the time the
rear car needs to shed a closing speed of up to 20 m/s, so a receding-horizon rear car
brakes too late and its game becomes infeasible (seen in simulation).
"""

from __future__ import annotations

from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, PRNGKeyArray

from ..games import DoubleIntegrator, Player, TrajectoryGame
from ._base import AbstractScenario
from ._prior import GoalMixture


class Highway(AbstractScenario):
    """Parameters of the highway scenario (metres, seconds). `params` are the desired
    speeds `(2,)`: ego (front) first, rear second. `sensor_noise`: the standard deviation
    of a dataset's speed observations by default (m/s; `generate_dataset`)."""

    dt: float = 0.3
    max_speed: float = 20.0
    max_acceleration: float = 5.0
    min_gap: float = 5.0
    control_weight: float = 0.1
    sensor_noise: float = 0.2
    horizon: int = eqx.field(default=15, static=True)
    episode_steps: int = eqx.field(default=76, static=True)
    name: ClassVar[str] = "highway"
    view: ClassVar[str] = "lane"

    def __check_init__(self):
        for field in ("dt", "max_speed", "max_acceleration", "min_gap"):
            value = getattr(self, field)
            if isinstance(value, int | float) and not value > 0:
                raise ValueError(f"Highway: {field} must be positive, got {value}")

    @property
    def speed_prior(self) -> GoalMixture:
        """Rear car's desired speed: unit-variance Gaussians at 30% and 70% of top speed."""
        v = self.max_speed
        return GoalMixture(
            weights=(0.5, 0.5),
            means=((0.3 * v,), (0.7 * v,)),
            stds=((1.0,), (1.0,)),
            names=("slow", "fast"),
            box=((0.0,), (v,)),
        )

    def params(self, ego_speed, rear_speed) -> Float[Array, " 2"]:
        return jnp.stack([jnp.asarray(ego_speed), jnp.asarray(rear_speed)]).astype(
            jnp.result_type(float)
        )

    def game(self) -> TrajectoryGame:
        dyn = DoubleIntegrator(dt=self.dt, dim=1)
        bounds = ((-jnp.inf, 0.0), (jnp.inf, self.max_speed))
        controls = ((-self.max_acceleration,), (self.max_acceleration,))
        players = (
            Player(dyn, _SpeedCost(self, 0), state_bounds=bounds, control_bounds=controls),
            Player(
                dyn,
                _SpeedCost(self, 1),
                constraints=_KeepGap(self),
                state_bounds=bounds,
                control_bounds=controls,
            ),
        )
        return TrajectoryGame(players=players, horizon=self.horizon, param_spec=(2,))

    def sample_episode(self, *, key: PRNGKeyArray) -> tuple[Array, Array]:
        k1, k2, k3 = jax.random.split(key, 3)
        dtype = jnp.result_type(float)
        v_ego = jax.random.uniform(k1, (), minval=0.0, maxval=self.max_speed, dtype=dtype)
        v_rear = self.speed_prior.sample(key=k2)[0]
        # Start at the desired speeds with room to brake away any closing speed.
        closing = jnp.maximum(v_rear - v_ego, 0.0)
        gap = (
            self.min_gap
            + closing**2 / (2 * 0.8 * self.max_acceleration)
            + jax.random.uniform(k3, (), minval=2.0, maxval=10.0, dtype=dtype)
        )
        x0 = jnp.stack([gap, v_ego, 0.0 * gap, v_rear])
        return x0, self.params(v_ego, v_rear)

    def observe(self, states: Float[Array, "W 4"]) -> Float[Array, "W 2"]:
        """Both cars' speeds: 2 numbers per step (30 per window)."""
        return states[:, jnp.array([1, 3])]

    def truth(self, params: Float[Array, " 2"]) -> Float[Array, " 1"]:
        return params[1:]

    @property
    def hidden_box(self) -> tuple[tuple[float], tuple[float]]:
        """The rear car's desired speed lies in `[0, max_speed]`."""
        return ((0.0,), (self.max_speed,))

    @property
    def hidden_prior(self) -> GoalMixture:
        return self.speed_prior

    @property
    def hidden_names(self) -> tuple[str]:
        return ("rear desired speed (m/s)",)

    def with_hidden(self, known: Float[Array, " 2"], hidden: Float[Array, " 1"]) -> Array:
        """Desired speeds `(2,)`: the ego's from `known`, the rear car's `hidden`."""
        return jnp.concatenate([jnp.asarray(known)[:1], jnp.asarray(hidden)])

    def brake(self, state: Float[Array, " 4"]) -> Float[Array, " 2"]:
        v = state[jnp.array([1, 3])]
        return jnp.clip(-v / self.dt, -self.max_acceleration, self.max_acceleration)


class _SpeedCost(eqx.Module):
    config: Highway
    player: int = eqx.field(static=True)

    def __call__(self, states, controls, speeds):
        v = states[self.player][1]
        a = controls[self.player][0]
        return (v - speeds[self.player]) ** 2 + self.config.control_weight * a**2


class _KeepGap(eqx.Module):
    config: Highway

    def __call__(self, states, controls, speeds):
        return (states[0][0] - states[1][0] - self.config.min_gap)[None]
