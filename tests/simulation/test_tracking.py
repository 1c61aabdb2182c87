"""PID tracking of the plans (`PIDTracking`): exact where it has nothing to correct,
closer to the plan with feedback than without it, and within the vehicles' limits."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from inverse_games.games import TrajectoryGame
from inverse_games.scenarios import Intersection
from inverse_games.simulation import PIDTracking

jax.config.update("jax_enable_x64", True)
SCENARIO = Intersection()
GAME = SCENARIO.game()


def _inputs(n=16, seed=0):
    rng = np.random.default_rng(seed)
    x = np.zeros((n, 8))
    x[:, [0, 1, 4, 5]] = rng.uniform(-0.5, 0.5, (n, 4))
    x[:, [2, 6]] = rng.uniform(0.0, 0.2, (n, 2))
    x[:, [3, 7]] = rng.uniform(-math.pi, math.pi, (n, 2))
    u = np.stack(
        [rng.uniform(-0.12, 0.12, n), rng.uniform(-0.7, 0.7, n)] * 2, axis=1
    )  # (a, delta) of both players, inside the bounds
    return jnp.asarray(x), jnp.asarray(u)


def test_without_lags_or_limits_a_vehicle_executes_its_control():
    ideal = PIDTracking(accel_time=0.0, steer_time=0.0, steer_rate=math.inf, substeps=1)
    x, u = _inputs()
    got, memory, _ = ideal.step(GAME, x, u, ideal.init(GAME, len(x), x.dtype))
    want = jax.vmap(GAME.step)(x, u)
    np.testing.assert_allclose(np.asarray(got), np.asarray(want), atol=1e-12)
    np.testing.assert_allclose(np.asarray(memory[..., :2]), np.asarray(u).reshape(-1, 2, 2))


def _speed_error(tracking, steps=6):
    """Mean |speed - planned speed| after each of `steps` steps of full acceleration from
    rest (a step in the command: the actuator lag shows)."""
    x, _ = _inputs(8, seed=1)
    x = x.at[:, [2, 6]].set(0.0)
    u = jnp.tile(jnp.array([0.05, 0.0]), (len(x), 2))  # half the bound: room for feedback
    memory = tracking.init(GAME, len(x), x.dtype)
    errors = []
    for _ in range(steps):
        want = jax.vmap(GAME.step)(x, u)
        x, memory, _ = tracking.step(GAME, x, u, memory)
        errors.append(float(jnp.mean(jnp.abs(x[:, [2, 6]] - want[:, [2, 6]]))))
    return np.array(errors)


def test_feedback_tracks_the_plan_closer_than_the_lagging_actuators_alone():
    with_pid = _speed_error(PIDTracking())
    open_loop = _speed_error(PIDTracking(speed_gains=(0.0, 0.0), heading_gain=0.0))
    # The first step from rest: the drivetrain's lag (0.3 s of a 0.1 s step) loses a
    # good part of the planned speed gain (0.012); feedback wins part of it back.
    assert open_loop[0] > 0.002 and np.all(with_pid < open_loop)
    # Once the actuator has caught up, the errors fall (it carries over between steps).
    assert with_pid[-1] < 0.5 * with_pid[0]


def test_the_vehicle_stays_within_its_limits():
    tracking = PIDTracking(speed_gains=(50.0, 50.0), heading_gain=50.0)  # hard feedback
    x, u = _inputs(32, seed=2)
    memory = tracking.init(GAME, len(x), x.dtype)
    for _ in range(5):
        x, memory, _ = tracking.step(GAME, x, 3 * u, memory)  # commands past the bounds
    speeds, actuators = np.asarray(x[:, [2, 6]]), np.asarray(memory[..., :2])
    assert np.all(np.abs(speeds) <= SCENARIO.max_speed + 1e-12)
    assert np.all(np.abs(actuators[..., 0]) <= SCENARIO.max_acceleration + 1e-12)
    assert np.all(np.abs(actuators[..., 1]) <= SCENARIO.max_steering + 1e-12)


def test_bad_settings_and_other_vehicles_are_refused():
    with pytest.raises(ValueError, match="gains must be >= 0"):
        PIDTracking(speed_gains=(-1.0, 0.0))
    with pytest.raises(ValueError, match="steer_rate > 0"):
        PIDTracking(steer_rate=0.0)
    with pytest.raises(ValueError, match="substeps must be an integer >= 1"):
        PIDTracking(substeps=0)
    tracking, x, u = PIDTracking(), *_inputs(4)
    memory = tracking.init(GAME, 4, x.dtype)
    with pytest.raises(ValueError, match=r"u has shape \(4, 3\), expected \(4, 4\)"):
        tracking.step(GAME, x, u[:, :3], memory)
    with pytest.raises(ValueError, match=r"memory has shape \(3, 2, 3\), expected"):
        tracking.step(GAME, x, u, memory[:3])
    from inverse_games.games import Player, Unicycle

    player = Player(dynamics=Unicycle(), cost=lambda x, u, p: jnp.sum(u[0] ** 2))
    game = TrajectoryGame(players=(player,), horizon=3)
    with pytest.raises(ValueError, match="player 0's dynamics are Unicycle"):
        PIDTracking().init(game, 1, jnp.float64)


def test_simulate_with_tracking_records_its_error():
    from inverse_games.evaluation import trial_inputs
    from inverse_games.simulation import simulate

    x0, params = trial_inputs(SCENARIO, 0, 0, 2)
    plain = simulate(SCENARIO, x0, params, steps=3)
    assert plain.tracking_error is None
    ideal = PIDTracking(accel_time=0.0, steer_time=0.0, steer_rate=math.inf, substeps=1)
    same = simulate(SCENARIO, x0, params, steps=3, tracking=ideal)
    np.testing.assert_allclose(np.asarray(same.states), np.asarray(plain.states), atol=1e-10)
    np.testing.assert_allclose(np.asarray(same.tracking_error), 0.0, atol=1e-10)
    lagging = simulate(SCENARIO, x0, params, steps=3, tracking=PIDTracking())
    error = np.asarray(lagging.tracking_error)
    assert error.shape == (2, 3) and np.all(error > 0) and np.all(error < 0.01)
    assert not np.allclose(np.asarray(lagging.states), np.asarray(plain.states))
