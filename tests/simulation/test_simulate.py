"""Receding-horizon simulation: behaviour of the built-in scenarios, the planner path,
recorded plans and the fallback when solves fail (on a scenario defined here).

The intersection simulation compiles in 10-15 s per batch size, so every intersection
run here uses the same batch of `E_INTERSECTION` episodes; the full episode is simulated
once (module fixture) and the shorter runs are compared with its first steps.
"""

from typing import ClassVar

import jax

jax.config.update("jax_enable_x64", True)

import equinox as eqx  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from inverse_games.games import FunctionDynamics, Player, TrajectoryGame  # noqa: E402
from inverse_games.scenarios import AbstractScenario, Highway, Intersection  # noqa: E402
from inverse_games.simulation import GroundTruth, simulate  # noqa: E402

E_INTERSECTION = 4
SHORT = 20


# ---- highway -------------------------------------------------------------------------------
def test_highway_rear_car_follows_a_slower_front_car_and_keeps_its_gap():
    hw = Highway()
    # Episode 0: the rear car wants 16 m/s behind a front car at 10 m/s, so it must slow
    # down to 10 m/s and stay behind. Episode 1: the rear car is slower (it starts at
    # 12 m/s, wants 8) and should end at its own desired speed, unaffected by the car in
    # front. Initial gaps leave room to brake (as in `Highway.sample_episode`).
    front, rear_fast, rear_slow = 10.0, 16.0, 8.0
    gap0 = hw.min_gap + (rear_fast - front) ** 2 / (2 * 0.8 * hw.max_acceleration) + 5.0
    x0 = jnp.array([[gap0, front, 0.0, rear_fast], [10.0, 15.0, 0.0, 12.0]])
    params = jnp.stack([hw.params(front, rear_fast), hw.params(15.0, rear_slow)])
    batch = simulate(hw, x0, params, record_plans=True)
    states = np.asarray(batch.states)
    assert states.shape == (2, hw.episode_steps + 1, 4)
    assert not np.asarray(batch.failures).any()
    assert not np.asarray(batch.ego_failures).any()
    gap = states[:, :, 0] - states[:, :, 2]
    assert gap.min() >= hw.min_gap - 1e-6, gap.min(axis=1)
    # The gap constraint really binds in episode 0: the rear car closes in to within a
    # metre of the minimum gap (at steady state its receding-horizon plans keep ~0.6 m
    # in hand: the gap is active later in each plan, not at its first step), and every
    # late plan runs into the minimum gap somewhere along its horizon.
    assert gap[0, -1] < hw.min_gap + 1.0
    plans = np.asarray(batch.plans)
    plan_gap = plans[0, -20:, :, 0] - plans[0, -20:, :, 2]
    np.testing.assert_allclose(plan_gap.min(axis=1), hw.min_gap, atol=1e-6)
    # Episode 0: rear speed ends at the front car's speed, well below its desired speed.
    assert abs(states[0, -1, 3] - states[0, -1, 1]) < 0.1
    assert abs(states[0, -1, 1] - front) < 0.1
    # Episode 1: the slower rear car ends near its own desired speed, the front near its.
    assert abs(states[1, -1, 3] - rear_slow) < 0.1
    assert abs(states[1, -1, 1] - 15.0) < 0.1
    # Speeds and accelerations respect their bounds.
    assert states[:, :, [1, 3]].min() >= -1e-8
    assert states[:, :, [1, 3]].max() <= hw.max_speed + 1e-8
    assert np.abs(np.asarray(batch.controls)).max() <= hw.max_acceleration + 1e-8


# ---- intersection --------------------------------------------------------------------------
@pytest.fixture(scope="module")
def intersection():
    """Full (76-step) episodes, opponent turning left (goal at the prior's left-turn
    mean), ego starting at different points of its start range; plans recorded."""
    scn = Intersection()
    lo, hi = scn.ego_start_range
    x0 = jax.vmap(scn.initial_state)(jnp.linspace(lo, hi, E_INTERSECTION))
    goal = jnp.asarray(scn.goal_prior.means[0])  # "left turn"
    params = jnp.stack([scn.params(goal)] * E_INTERSECTION)
    batch = simulate(scn, x0, params, record_plans=True)
    return scn, x0, params, batch


def test_intersection_opponent_reaches_its_goal_without_collision(intersection):
    scn, _, params, batch = intersection
    states = np.asarray(batch.states)
    assert states.shape == (E_INTERSECTION, scn.episode_steps + 1, 8)
    goal = np.asarray(params)[:, 1]
    end_error = np.linalg.norm(states[:, -1, 4:6] - goal, axis=1)
    assert end_error.max() < 0.05, end_error
    # The collision term of the paper's cost is soft (a cubic penalty on intrusion into
    # d_min + margin), so the equilibrium may let the cars come closer than d_min: the
    # 700-episode dataset's smallest distance is 0.10 = 0.63 d_min (with the plain solver
    # of earlier releases too); a collision course brings the centres to 0.01-0.02.
    # These four episodes stay above 0.66 d_min (smallest 0.1065; 0.125 with the plain
    # solver, which failed 5 steps here instead of 3). 0.6 d_min is our threshold.
    dist = np.linalg.norm(states[:, :, 0:2] - states[:, :, 4:6], axis=2)
    assert dist.min() > 0.6 * scn.d_min, dist.min(axis=1)
    failures = int(np.asarray(batch.failures).sum())
    n_steps = E_INTERSECTION * scn.episode_steps
    print(
        f"intersection: {failures} failed solves of {n_steps}, "
        f"{int(np.asarray(batch.rescued).sum())} rescued, min distance {dist.min():.3f} "
        f"(d_min {scn.d_min:.3f}), goal error {end_error.max():.4f}"
    )
    assert failures <= 0.05 * n_steps  # a few, handled by the fallback
    assert not np.asarray(batch.ego_failures).any()  # no planner: no ego failures


def test_recorded_plans_start_at_the_current_state(intersection):
    scn, _, _, batch = intersection
    plans, states = np.asarray(batch.plans), np.asarray(batch.states)
    assert plans.shape == (E_INTERSECTION, scn.episode_steps, scn.horizon + 1, 8)
    np.testing.assert_allclose(plans[:, :, 0], states[:, :-1], rtol=0, atol=1e-12)
    # Where the solve succeeded the next state is the plan's second row (the first
    # planned control was applied to the true dynamics, which are the game's).
    ok = ~np.asarray(batch.failures)
    np.testing.assert_allclose(plans[:, :, 1][ok], states[:, 1:][ok], rtol=0, atol=1e-10)


def test_plans_are_not_recorded_by_default(intersection):
    scn, x0, params, batch = intersection
    short = simulate(scn, x0, params, steps=SHORT)
    assert short.plans is None
    # Simulation is deterministic: a shorter run is the start of the longer one.
    np.testing.assert_allclose(
        np.asarray(short.states), np.asarray(batch.states)[:, : SHORT + 1], rtol=0, atol=1e-12
    )


def test_ground_truth_planner_matches_the_shared_solve(intersection):
    scn, x0, params, batch = intersection
    gt = simulate(scn, x0, params, steps=SHORT, planner=GroundTruth(scn))
    assert not np.asarray(gt.ego_failures).any()
    np.testing.assert_allclose(
        np.asarray(gt.states), np.asarray(batch.states)[:, : SHORT + 1], rtol=0, atol=1e-8
    )
    np.testing.assert_allclose(
        np.asarray(gt.controls), np.asarray(batch.controls)[:, :SHORT], rtol=0, atol=1e-7
    )


def test_simulate_rejects_bad_inputs():
    hw = Highway()
    with pytest.raises(ValueError, match="steps must be >= 1"):
        simulate(hw, jnp.zeros((1, 4)), jnp.zeros((1, 2)), steps=0)
    with pytest.raises(ValueError, match=r"expected \(E, 4\)"):
        simulate(hw, jnp.zeros((1, 3)), jnp.zeros((1, 2)), steps=1)


# ---- fallback on failed solves, with a scenario defined outside the library ---------------
DT = 0.5  # module constants: the dynamics function is compared by identity (compile cache)
MAX_ACCELERATION = 1.0


def _car(x, u):
    """1-D car, state `(position, speed)`, control acceleration (exact discretisation)."""
    return jnp.stack([x[0] + x[1] * DT + 0.5 * u[0] * DT**2, x[1] + u[0] * DT])


class _SpeedCost(eqx.Module):
    player: int = eqx.field(static=True)

    def __call__(self, states, controls, speeds):
        v, a = states[self.player][1], controls[self.player][0]
        return (v - speeds[self.player]) ** 2 + 0.1 * a**2


class _Wall(eqx.Module):
    wall: float

    def __call__(self, states, controls, speeds):
        return (self.wall - states[1][0])[None]


class WallScenario(AbstractScenario):
    """Two cars in parallel lanes; car 1's lane ends at a wall (`position <= wall` at every
    step, speeds >= 0). Its horizon (3 steps, 1.5 s) is shorter than the 4 s it needs to
    stop from 4 m/s, so a fast car 1 sees the wall too late: its game becomes infeasible
    and every solve from then on fails (once past the wall it cannot go back). A car at
    1 m/s can always stop in time. Nothing in the simulator knows about this class."""

    wall: float = 11.0
    horizon: int = eqx.field(default=3, static=True)
    episode_steps: int = eqx.field(default=14, static=True)
    name: ClassVar[str] = "wall"

    def game(self):
        dyn = FunctionDynamics(_car, state_dim=2, control_dim=1)
        controls = ((-MAX_ACCELERATION,), (MAX_ACCELERATION,))
        speeds = ((-jnp.inf, 0.0), (jnp.inf, jnp.inf))
        players = (
            Player(dyn, _SpeedCost(0), control_bounds=controls),
            Player(
                dyn,
                _SpeedCost(1),
                constraints=_Wall(self.wall),
                state_bounds=speeds,
                control_bounds=controls,
            ),
        )
        return TrajectoryGame(players=players, horizon=self.horizon)

    def sample_episode(self, *, key):
        del key
        return jnp.array([0.0, 4.0, 0.0, 4.0]), jnp.array([4.0, 4.0])

    def observe(self, states):
        return states[:, jnp.array([1, 3])]

    def truth(self, params):
        return params[1:]

    def brake(self, state):
        v = state[jnp.array([1, 3])]
        return jnp.clip(-v / DT, -MAX_ACCELERATION, MAX_ACCELERATION)


@pytest.mark.parametrize("rescue", [False, True])
def test_failed_solves_fall_back_to_the_last_plan_then_brake(rescue):
    scn = WallScenario()
    # Episode 0 drives car 1 into the wall at 4 m/s; episode 1 approaches it at 1 m/s.
    x0 = jnp.array([[0.0, 4.0, 0.0, 4.0], [0.0, 1.0, 5.0, 1.0]])
    params = jnp.array([[4.0, 4.0], [1.0, 1.0]])
    # An infeasible game cannot be rescued either: with `rescue=True` the retries run and
    # fail, and the fallback is the same.
    batch = simulate(scn, x0, params, record_plans=True, rescue=rescue)
    failures = np.asarray(batch.failures)
    states, controls = np.asarray(batch.states), np.asarray(batch.controls)
    plans = np.asarray(batch.plans)
    steps, horizon = scn.episode_steps, scn.horizon

    # The slow car stops at the wall: no failure.
    assert not failures[1].any()
    assert states[1, :, 2].max() <= scn.wall + 1e-6
    assert states[1, -1, 2] > scn.wall - 0.5  # it did drive up to the wall

    # The fast car: some successful steps, then failures to the end, long enough to use
    # up the last plan and brake.
    first = int(np.argmax(failures[0]))
    assert failures[0].any() and first >= 1
    assert not failures[0, :first].any() and failures[0, first:].all()
    assert steps - first > horizon
    assert not np.asarray(batch.ego_failures).any()  # no planner
    assert not np.asarray(batch.rescued).any()  # nothing to rescue

    # Planned joint controls, recovered from the planned speeds: a_t = (v_{t+1} - v_t)/dt.
    def planned_controls(step):
        return np.diff(plans[0, step][:, [1, 3]], axis=0) / DT  # (T, 2)

    last = first - 1  # the last successful plan
    for t in range(steps):
        if t < first:  # success: the first control of this step's plan
            expected = planned_controls(t)[0]
        elif t - last < horizon:  # failure: the last plan, shifted by the steps since
            expected = planned_controls(last)[t - last]
        else:  # no plan left: brake
            expected = np.asarray(scn.brake(jnp.asarray(states[0, t])))
        np.testing.assert_allclose(controls[0, t], expected, rtol=0, atol=1e-9, err_msg=f"t={t}")
    # Braking really happened (this brake is not the zero default): car 1 was still
    # moving when the last plan ran out, and the brake slowed it down.
    brake_from = last + horizon
    assert states[0, brake_from, 3] > 0 and controls[0, brake_from, 1] < 0


def test_a_window_longer_than_the_episode_is_refused_naming_the_steps():
    import jax.numpy as jnp

    from inverse_games.simulation import History

    history = History(states=jnp.zeros((2, 4, 3)), t=jnp.asarray(3, jnp.int32))
    first, seen = history.window(3)
    assert first.shape == (2, 3) and seen.shape == (2, 3, 3)
    with pytest.raises(
        ValueError, match="3 simulation steps, fewer than the planner's window of 15"
    ):
        history.window(15)
