"""A small scenario for fast inference tests: two cars on a line (1-D double integrators)
with quadratic costs, no constraints (a linear-quadratic game: the equilibrium, hence the
observation, is affine in the goals). The opponent's goal is hidden, in [-1, 1], drawn
from a two-component mixture; the ego's goal is known. Horizon 4, episodes of 10 steps."""

from __future__ import annotations

from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp

from inverse_games.games import DoubleIntegrator, Player, TrajectoryGame
from inverse_games.scenarios import AbstractScenario, GoalMixture, register_scenario


@register_scenario
class ToyLine(AbstractScenario):
    dt: float = 0.5
    control_weight: float = 0.1
    coupling: float = 0.2
    horizon: int = eqx.field(default=4, static=True)
    episode_steps: int = eqx.field(default=10, static=True)
    name: ClassVar[str] = "toy-line"

    @property
    def hidden_box(self):
        return ((-1.0,), (1.0,))

    @property
    def hidden_prior(self):
        return GoalMixture(
            weights=(0.5, 0.5),
            means=((-0.5,), (0.5,)),
            stds=((0.15,), (0.15,)),
            names=("left", "right"),
            box=self.hidden_box,
        )

    def with_hidden(self, known, hidden):
        return jnp.concatenate([jnp.asarray(known)[:1], jnp.asarray(hidden)])

    def game(self):
        dyn = DoubleIntegrator(dt=self.dt, dim=1)
        players = tuple(Player(dyn, _Cost(self, i)) for i in range(2))
        return TrajectoryGame(players=players, horizon=self.horizon)

    def sample_episode(self, *, key):
        k1, k2 = jax.random.split(key)
        dtype = jnp.result_type(float)
        p0 = jax.random.uniform(k1, (), minval=-0.2, maxval=0.2, dtype=dtype)
        x0 = jnp.stack([p0, 0.0 * p0, 0.0 * p0, 0.0 * p0])
        goal = self.hidden_prior.sample(key=k2)
        return x0, jnp.concatenate([jnp.ones((1,), dtype), goal])

    def observe(self, states):
        return states[:, 2:]  # opponent position and velocity

    def truth(self, params):
        return params[1:]


class _Cost(eqx.Module):
    config: ToyLine
    player: int = eqx.field(static=True)

    def __call__(self, states, controls, goals):
        i = self.player
        p = states[i][0]
        gap = states[0][0] - states[1][0]
        return (
            (p - goals[i]) ** 2
            + self.config.control_weight * controls[i][0] ** 2
            + self.config.coupling * gap**2
        )
