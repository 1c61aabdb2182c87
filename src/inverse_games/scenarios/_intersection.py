"""The two-car intersection of the paper (ego = player 0, opponent = player 1).

All numbers live in `Intersection`; they default to the authors' experiment code
(../shared/reference/experiment_settings.md). Units are scaled down: the roads are
`lane_width = 0.6` wide (two lanes of 0.3), the vertical road runs from
`y = -lane_length / 2` to `+lane_length / 2`; time step 0.1 s.

Ego drives north in the right lane of the vertical road (`x = lane_width / 4`); the
opponent enters from the north in the other lane and either turns left (towards east) or
goes straight on; its goal is the unknown parameter.

Inconsistency in the reference: one inference script uses `lane_width = 0.45`; the data
and training use 0.6, which is what we use everywhere.

Lane constraints follow the authors' code exactly, which is looser than "corridors"
suggests: the ego keeps `r <= x <= lw/2 - r`; the opponent only keeps to the union of the
half-planes `x <= -r` (its half of the vertical road) and `y <= -r` (the southern half of
the horizontal road), joined by a smooth max of sharpness 5 (which rounds the corner by up
to ln(2)/5 = 0.14). There is no outer road edge for the opponent; the turn radius of the
authors' roadway (0.3) only shapes wall segments their constraint does not use, so it is
not a parameter here.

Collision avoidance (`Intersection.collision`):

- `"soft"` (default, the paper's): a cubic penalty on `d_min + collision_margin - dist`
  in both players' costs. It is only a penalty: with the authors' weights every left-turn
  episode brings the cars closer than `d_min` (smallest distance about 0.10 against
  `d_min = 0.16` over the 700-episode dataset).
- `"hard"`: `dist >= d_min` is a *shared* constraint of both players at every stage, and
  the penalty term is dropped from the costs (the clean generalised Nash problem: goal
  and control effort only, coupled through the constraint). A GNEP with a shared
  constraint has many equilibria; the solver finds the *variational* one, in which the
  constraint has a single multiplier entering both players' KKT conditions (it is a
  `TrajectoryGame(shared_constraints=...)` group of owner `-1`; `GNEP`, `KKTStructure`
  and `StagewiseStructure` give owner `-1` rows one multiplier in every player's
  Lagrangian), i.e. the players bear the "price" of keeping apart equally. The row is
  `sqrt(dx^2 + dy^2 + eps) - sqrt(d_min^2 + eps) >= 0` with `eps = distance_regulariser`:
  exactly `|p_0 - p_1| >= d_min` (the threshold is regularised like the distance, so
  `eps` does not loosen it), and smooth with bounded derivatives even at coincident
  centres, which trial points of the Newton line search can reach. Keeping `eps = 1e-4`
  costs nothing (it changes no feasible set) and matches the soft term's distance.

  Measured (bench/collision.py, 100 dataset episodes, ground truth): the hard mode keeps
  the true distance at `d_min` to 1e-11 in every episode (soft: 0.104, 347 steps below
  `d_min`); the distance can only drop below it while the cars brake after `horizon`
  consecutive failed solves. It fails more steps than the soft game (104 against 48,
  about 1.3 times the simulation time): the solve fails when contact enters the end of
  the horizon and the shifted warm start is poor. Keeping the penalty as well (measured
  too, 78 failed steps in 30 episodes against 104 in 24) gives no clear gain, so the
  hard mode is the clean GNEP without it.
"""

from __future__ import annotations

import dataclasses
import math
from typing import ClassVar, Literal

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, PRNGKeyArray

from ..games import Bicycle, Player, Trajectory, TrajectoryGame, smooth_max
from ._base import AbstractScenario
from ._prior import GoalMixture

# The paper's collision threshold rule (the smallest GT minimum distance) on the 6950
# trials screened for the S1 study (bench/results/evaluate.json `s1_study`): a study of a
# few trials takes this instead of its own few GT runs' smallest distance.
REFERENCE_THRESHOLD = 0.09171238507183402
REFERENCE_TRIALS = 6950

# Intent weights (left turn, straight) of the opponent under each visual cue
# (`inverse_games.rendering`): under "type" a fifth of the opponents are trucks, which
# never turn left, and the cars turn left or go straight 50/50.
CUE_WEIGHTS: dict[str, tuple[float, float]] = {
    "none": (0.5, 0.5),
    "colour": (0.5, 0.5),
    "type": (0.4, 0.6),
}


class Intersection(AbstractScenario):
    """Parameters of the intersection scenario (one documented place).

    Geometry (length units): `lane_length`, `lane_width`, `vehicle_radius`.
    Vehicles: kinematic bicycle with `wheelbase`, step `dt` (s), `|v| <= max_speed`,
    `|a| <= max_acceleration`, `|steering| <= max_steering` (rad).
    Cost (paper eq. (game-cost), averaged over the horizon):
    `|p_{t+1} - goal|^2 + control_weight |u_t|^2
    + collision_weight * max(0, d_min + collision_margin - dist)^3`,
    `dist = sqrt(dx^2 + dy^2 + distance_regulariser)`, `d_min = 2 vehicle_radius`.
    Collision (`collision`, static): `"soft"` (default) is the paper's penalty above;
    `"hard"` drops the penalty (`collision_weight` and `collision_margin` are then
    unused) and makes `dist >= d_min` a shared constraint of both players at every
    stage, solved for the variational equilibrium (one multiplier; see the module).
    Lanes: ego keeps `vehicle_radius <= x <= lane_width/2 - vehicle_radius`; the opponent
    keeps to the union of its straight and left-turn corridors,
    `smooth_max(-r - x, -r - y; lane_sharpness) >= 0`.
    Sensing: `sensor_noise` is the standard deviation of the Gaussian noise a dataset's
    observations carry by default (`generate_dataset`; length units for positions,
    radians for the heading): 0.01, about 12 cm and 0.6 degrees at the scale of a
    3.5 m lane (0.3 here). The paper's data are noise-free (`generate --noise 0`).
    Visual cue (`cue`, static): what a camera frame of the opponent says of its intent
    (`inverse_games.rendering.sample_looks`): `"none"` (default), `"colour"` (blue turns
    left, red goes straight) or `"type"` (trucks never turn left; intent weights 0.4/0.6,
    `CUE_WEIGHTS`, which the goal prior takes).
    """

    lane_length: float = 2.0
    lane_width: float = 0.6
    vehicle_radius: float = 0.08
    wheelbase: float = 0.1
    dt: float = 0.1
    max_speed: float = 0.2
    max_acceleration: float = 0.12
    max_steering: float = math.pi / 4
    horizon: int = eqx.field(default=15, static=True)
    episode_steps: int = eqx.field(default=76, static=True)
    control_weight: float = 0.1
    collision_weight: float = 400.0
    collision_margin: float = 0.0225
    distance_regulariser: float = 1e-4
    lane_sharpness: float = 5.0
    collision: Literal["soft", "hard"] = eqx.field(default="soft", static=True)
    restart_min_distance: float = 0.5
    sensor_noise: float = 0.01
    cue: Literal["none", "colour", "type"] = eqx.field(default="none", static=True)
    name: ClassVar[str] = "intersection"
    view: ClassVar[str] = "road"

    def __check_init__(self):
        if self.cue not in CUE_WEIGHTS:
            raise ValueError(
                f"Intersection: cue must be one of {tuple(CUE_WEIGHTS)}, got {self.cue!r}"
            )
        if self.collision not in ("soft", "hard"):
            raise ValueError(
                "Intersection: collision must be 'soft' (the paper's penalty) or 'hard' "
                f"(shared constraint dist >= d_min), got {self.collision!r}"
            )
        for name in (
            "lane_length",
            "lane_width",
            "vehicle_radius",
            "wheelbase",
            "dt",
            "max_speed",
            "max_acceleration",
            "max_steering",
        ):
            value = getattr(self, name)
            if isinstance(value, int | float) and not value > 0:
                raise ValueError(f"Intersection: {name} must be positive, got {value}")
        if isinstance(self.lane_width, float) and self.lane_width <= 4 * self.vehicle_radius:
            raise ValueError("Intersection: lane_width must exceed 4 vehicle radii")

    # ---- derived quantities --------------------------------------------------------------
    @property
    def d_min(self) -> float:
        """Minimum allowed distance between the cars' centres, `2 r`."""
        return 2 * self.vehicle_radius

    @property
    def ego_goal(self) -> tuple[float, float]:
        return (self.lane_width / 4, self.lane_length / 4)

    @property
    def goal_box(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """`((x_lo, y_lo), (x_hi, y_hi))` of admissible opponent goals."""
        lw, r = self.lane_width, self.vehicle_radius
        return ((-(lw / 2 - r), -lw), (lw, -r))

    @property
    def goal_prior(self) -> GoalMixture:
        lw, r = self.lane_width, self.vehicle_radius
        return GoalMixture(
            weights=CUE_WEIGHTS[self.cue],
            means=((0.75 * lw, -0.25 * lw), (-0.25 * lw, -0.75 * lw)),
            stds=((lw / 32, (lw / 2 - 2 * r) / 6), ((lw / 2 - 2 * r) / 6, lw / 32)),
            names=("left turn", "straight"),
            box=self.goal_box,
        )

    @property
    def ego_start_range(self) -> tuple[float, float]:
        """Range of the ego's initial `y` (uniform in the experiments)."""
        return (-self.lane_length / 1.94, -self.lane_length / 2.55)

    def initial_state(self, ego_y: float | Array) -> Float[Array, " 8"]:
        """Joint initial state: ego `(lw/4, ego_y, 0, pi/2)`, opponent `(-r, ll/2.5, 0, -pi/2)`.

        `ego_y` is a scalar; `jax.vmap` this for a batch."""
        ego_y = jnp.asarray(ego_y, dtype=jnp.result_type(float))
        if ego_y.ndim != 0:
            raise ValueError(f"ego_y must be a scalar (vmap for batches), got shape {ego_y.shape}")
        ego = jnp.stack(
            [
                jnp.full_like(ego_y, self.lane_width / 4),
                ego_y,
                jnp.zeros_like(ego_y),
                jnp.full_like(ego_y, math.pi / 2),
            ]
        )
        opp = jnp.array(
            [-self.vehicle_radius, self.lane_length / 2.5, 0.0, -math.pi / 2], dtype=ego.dtype
        )
        return jnp.concatenate([ego, opp])

    def approach_state(self) -> Float[Array, " 8"]:
        """A mid-episode joint state: both cars at full speed, 0.7 lane widths (ego) and
        0.53 lane widths (opponent) before the centre of the crossing, where the two
        intents lead to visibly different equilibria."""
        lw, r, v = self.lane_width, self.vehicle_radius, self.max_speed
        return jnp.array(
            [lw / 4, -0.7 * lw, v, math.pi / 2, -r, 0.53 * lw, v, -math.pi / 2],
            dtype=jnp.result_type(float),
        )

    def params(self, opponent_goal: Float[ArrayLike, " 2"]) -> Float[Array, "2 2"]:
        """Game parameters: the goals of both players `(2, 2)`, ego goal first."""
        goal = jnp.asarray(opponent_goal, dtype=jnp.result_type(float))
        if goal.shape != (2,):
            raise ValueError(f"opponent_goal must have shape (2,), got {goal.shape}")
        return jnp.stack([jnp.asarray(self.ego_goal, dtype=goal.dtype), goal])

    # ---- the scenario interface ----------------------------------------------------------
    def sample_episode(self, *, key: PRNGKeyArray) -> tuple[Array, Array]:
        """Ego start uniform in `ego_start_range`, opponent goal from `goal_prior`."""
        k1, k2 = jax.random.split(key)
        lo, hi = self.ego_start_range
        ego_y = jax.random.uniform(k1, (), minval=lo, maxval=hi, dtype=jnp.result_type(float))
        return self.initial_state(ego_y), self.params(self.goal_prior.sample(key=k2))

    def observe(self, states: Float[Array, "W 8"]) -> Float[Array, "W 4"]:
        """Ego `py` and opponent `(px, py, heading)`: 4 numbers per step (60 per window)."""
        return states[:, jnp.array([1, 4, 5, 7])]

    def truth(self, params: Float[Array, "2 2"]) -> Float[Array, " 2"]:
        """The opponent goal."""
        return params[1]

    @property
    def hidden_box(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """The opponent goal's box (`goal_box`)."""
        return self.goal_box

    @property
    def hidden_prior(self) -> GoalMixture:
        return self.goal_prior

    @property
    def hidden_names(self) -> tuple[str, str]:
        return ("opponent goal x", "opponent goal y")

    def with_hidden(self, known: Float[Array, " 4"], hidden: Float[Array, " 2"]) -> Array:
        """Goals `(2, 2)`: the ego goal from `known` (flat goals, ego first), the opponent
        goal `hidden`."""
        return jnp.stack([jnp.asarray(known)[:2], jnp.asarray(hidden)])

    def admissible(self, trajectory: Trajectory, params: Float[Array, "2 2"]) -> Array:
        """Equilibrium selection: a solution found only after the solver left the plain
        Newton path from the warm start (a continuation or a restart, which can drift or
        jump to another equilibrium) is adopted if its predicted cars stay at least
        `restart_min_distance * d_min` apart (0.08 by default) over the horizon. Why:
        restarts of stalled close-interaction solves converge about three times in four,
        but often to equilibria with the cars on a collision course (predicted distances
        0.01-0.02), while the equilibria tracked from the warm start come to 0.10 (0.63
        d_min) with the paper's soft penalty; 0.5 d_min separates the two (0.75 d_min
        rejected legitimate close equilibria: 15 failed steps instead of 3 in a left-turn
        episode). In the hard mode every solution keeps `d_min`."""
        p0, p1 = trajectory.states[0][1:, :2], trajectory.states[1][1:, :2]
        dist = jnp.sqrt(jnp.sum((p0 - p1) ** 2, axis=-1))
        return jnp.min(dist) >= self.restart_min_distance * self.d_min

    @property
    def reference_threshold(self) -> tuple[float, str] | None:
        """The smallest GT minimum distance over the 6950 trials screened for the S1
        study (seed 0; bench/results/evaluate.json `s1_study.threshold`), for this
        scenario's default settings only (`None` for any other: another geometry or
        cost moves the closest approach)."""
        if any(
            getattr(self, f.name) != getattr(_DEFAULT, f.name) for f in dataclasses.fields(self)
        ):
            return None
        return REFERENCE_THRESHOLD, (
            f"the smallest GT minimum distance of {REFERENCE_TRIALS} reference trials "
            "(seed 0), stored with the scenario"
        )

    def ego_steering(self, controls: Float[np.ndarray, "... 4"]) -> Float[np.ndarray, "..."]:
        """The ego's steering angle (rad), its second control `(acceleration, steering)`."""
        return controls[..., 1]

    def trial_groups(self, batch) -> np.ndarray:
        """The paper's S1, S2, S3 (`intersection_groups`)."""
        from ._groups import intersection_groups  # _groups imports this module

        return intersection_groups(self, batch)

    def brake(self, state: Float[Array, " 8"]) -> Float[Array, " 4"]:
        """Both cars decelerate as hard as allowed towards standstill, wheels straight."""
        v = state[jnp.array([2, 6])]
        a = jnp.clip(-v / self.dt, -self.max_acceleration, self.max_acceleration)
        return jnp.stack([a[0], 0.0 * a[0], a[1], 0.0 * a[1]])

    # ---- the game -------------------------------------------------------------------------
    def game(self) -> TrajectoryGame:
        """The intersection game; its `params` are the goals `(2, 2)` (see `params`)."""
        dynamics = Bicycle(dt=self.dt, wheelbase=self.wheelbase)
        inf = math.inf
        state_bounds = ((-inf, -inf, -self.max_speed, -inf), (inf, inf, self.max_speed, inf))
        control_bounds = (
            (-self.max_acceleration, -self.max_steering),
            (self.max_acceleration, self.max_steering),
        )
        players = tuple(
            Player(
                dynamics=dynamics,
                cost=_GoalCost(self, i),
                constraints=_EgoLane(self) if i == 0 else _OpponentLane(self),
                state_bounds=state_bounds,
                control_bounds=control_bounds,
            )
            for i in range(2)
        )
        shared = _Separation(self) if self.collision == "hard" else None
        return TrajectoryGame(
            players=players, horizon=self.horizon, shared_constraints=shared, param_spec=(2, 2)
        )


_DEFAULT = Intersection()


class _GoalCost(eqx.Module):
    config: Intersection
    player: int = eqx.field(static=True)

    def __call__(self, states, controls, goals):
        # Stage t of paper eq. (game-cost); divided by T so the total is the horizon mean
        # used by the authors' code.
        c = self.config
        i, j = self.player, 1 - self.player
        p_i, p_j = states[i][:2], states[j][:2]
        stage = jnp.sum((p_i - goals[i]) ** 2) + c.control_weight * jnp.sum(controls[i] ** 2)
        if c.collision == "soft":
            dist = jnp.sqrt(jnp.sum((p_i - p_j) ** 2) + c.distance_regulariser)
            hinge = jnp.maximum(0.0, c.d_min + c.collision_margin - dist)
            stage = stage + c.collision_weight * hinge**3
        return stage / c.horizon


class _Separation(eqx.Module):
    """Shared row `dist - sqrt(d_min^2 + eps) >= 0` (hard collision avoidance): exactly
    `|p_0 - p_1| >= d_min`, with the distance regularised as in the soft term."""

    config: Intersection

    def __call__(self, states, controls, goals):
        c = self.config
        eps = c.distance_regulariser
        dist = jnp.sqrt(jnp.sum((states[0][:2] - states[1][:2]) ** 2) + eps)
        return (dist - jnp.sqrt(c.d_min**2 + eps))[None]


class _EgoLane(eqx.Module):
    config: Intersection

    def __call__(self, states, controls, goals):
        x = states[0][0]
        r, lw = self.config.vehicle_radius, self.config.lane_width
        return jnp.stack([x - r, lw / 2 - r - x])


class _OpponentLane(eqx.Module):
    config: Intersection

    def __call__(self, states, controls, goals):
        px, py = states[1][0], states[1][1]
        r = self.config.vehicle_radius
        return smooth_max(jnp.stack([-r - px, -r - py]), self.config.lane_sharpness)[None]


def road_polygon(config: Intersection) -> np.ndarray:
    """Vertices `(12, 2)` of the drivable cross (for drawing), counter-clockwise from the
    west arm's upper edge: the upper half, then its mirror image below the x axis."""
    ll, h = config.lane_length, config.lane_width / 2
    top = np.array([(-ll / 3, h), (-h, h), (-h, ll / 2), (h, ll / 2), (h, h), (ll / 3, h)])
    return np.concatenate([top, top[::-1] * np.array([1.0, -1.0])])
