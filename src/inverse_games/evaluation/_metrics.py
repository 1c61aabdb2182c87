"""Per-trial measurements of simulated episodes: what the study's tables are made of.

`trial_metrics` turns one planner's `EpisodeBatch` (one episode per trial) into numpy
arrays `(E,)`: the minimum inter-agent distance (safety), the ego's realised game cost
(efficiency), the steering effort (comfort), solve-failure counts and the trial group.
The scenario-specific parts (where the cars' positions are in the state, which control
is the steering angle, how trials are grouped) live behind `StudyAdapter`. By default
they are the scenario's own hooks (`AbstractScenario.agent_positions`, `ego_steering`,
`trial_groups`, `ScenarioAdapter`), so any scenario runs through the study;
`IntersectionAdapter` adds the intersection's other grouping rule.
"""

from __future__ import annotations

import dataclasses
from typing import Literal, Protocol, runtime_checkable

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Float, Int

from ..scenarios import AbstractScenario, Intersection, intersection_groups
from ..simulation import EpisodeBatch


@runtime_checkable
class StudyAdapter(Protocol):
    """What the metrics need to know about a scenario beyond its game."""

    def positions(
        self, states: Float[np.ndarray, "E S1 nx"]
    ) -> tuple[Float[np.ndarray, "E S1 k"], Float[np.ndarray, "E S1 k"]]:
        """`(ego, opponent)` positions (length units) from joint states."""
        ...

    def steering(self, controls: Float[np.ndarray, "E S nu"]) -> Float[np.ndarray, "E S"]:
        """The ego's steering control at every step (rad)."""
        ...

    def groups(self, batch: EpisodeBatch) -> np.ndarray:
        """`(E,)` group labels (strings) of the episodes of a ground-truth run."""
        ...


@dataclasses.dataclass(frozen=True)
class ScenarioAdapter:
    """`StudyAdapter` of any scenario: its own hooks (`AbstractScenario.agent_positions`,
    `ego_steering`, `trial_groups`)."""

    scenario: AbstractScenario

    def positions(self, states):
        return self.scenario.agent_positions(states)

    def steering(self, controls):
        return self.scenario.ego_steering(controls)

    def groups(self, batch):
        return self.scenario.trial_groups(batch)


@dataclasses.dataclass(frozen=True)
class IntersectionAdapter:
    """`StudyAdapter` of `Intersection`: positions are `(px, py)` of each car's
    `(px, py, v, heading)` block, the steering angle is the ego's second control
    `(acceleration, steering)`, and groups follow `intersection_groups` with `rule`."""

    scenario: Intersection
    rule: Literal["crossing", "box"] = "crossing"

    def positions(self, states):
        nx0 = self.scenario.game().state_dims[0]
        return states[..., 0:2], states[..., nx0 : nx0 + 2]

    def steering(self, controls):
        return controls[..., 1]

    def groups(self, batch):
        return intersection_groups(self.scenario, batch, rule=self.rule)


def adapter_for(scenario: AbstractScenario) -> StudyAdapter:
    """The `StudyAdapter` of `scenario`: its own hooks (`ScenarioAdapter`). Pass another
    `adapter=` to `trial_metrics` to measure or group otherwise."""
    if not isinstance(scenario, AbstractScenario):
        raise TypeError(f"adapter_for: {scenario!r} is not an AbstractScenario")
    return ScenarioAdapter(scenario)


@dataclasses.dataclass(frozen=True)
class TrialMetrics:
    """Measurements of `E` trials (one planner), each a numpy array `(E,)`.

    Attributes:
        min_distance: the smallest distance between the ego's and the opponent's
            positions over all `S + 1` states of the episode (length units; for the
            intersection, between the cars' centres, `d_min = 0.16`).
        ego_cost: the ego's realised game cost (paper eq. (game-cost)) of the executed
            trajectory with its true parameters: `sum_{t=0}^{S-1} c_0(x_{t+1}, u_t,
            theta)`, the scenario game's player-0 stage cost summed over the episode
            (instead of over a planning horizon). It inherits the game's normalisation:
            the intersection's stage cost is divided by the horizon `T = 15` (the
            authors' horizon mean), so this is the episode's sum over `T`.
        steering: steering effort `sum_t eta_t^2` of the ego's applied steering angles
            over the `S` steps (rad^2).
        ego_failures: number of steps at which the ego's planner failed to solve (it
            then executed its previous plan or braked).
        ego_failure_rate: `ego_failures / S`.
        opponent_failures: the same for the opponent's (ground-truth) solve.
        opponent_failure_rate: `opponent_failures / S`.
        ego_brake_steps: steps at which the ego braked because no plan was left
            (`EpisodeBatch.ego_fallback == 2`).
        group: group labels (`"S1"`, `"S2"`, `"S3"` for the intersection).
    """

    min_distance: Float[np.ndarray, " E"]
    ego_cost: Float[np.ndarray, " E"]
    steering: Float[np.ndarray, " E"]
    ego_failures: Int[np.ndarray, " E"]
    ego_failure_rate: Float[np.ndarray, " E"]
    opponent_failures: Int[np.ndarray, " E"]
    opponent_failure_rate: Float[np.ndarray, " E"]
    ego_brake_steps: Int[np.ndarray, " E"]
    group: np.ndarray

    def __post_init__(self):
        n = {f.name: np.shape(getattr(self, f.name)) for f in dataclasses.fields(self)}
        if len(set(n.values())) != 1 or len(next(iter(n.values()))) != 1:
            raise ValueError(f"TrialMetrics: every field must be one array (E,), got {n}")

    @property
    def n_trials(self) -> int:
        return len(self.min_distance)


def ego_realised_cost(scenario: AbstractScenario, batch: EpisodeBatch) -> Float[np.ndarray, " E"]:
    """`(E,)` the ego's realised game cost of each episode (see `TrialMetrics.ego_cost`):
    the scenario game's `players[0].cost(states_t, controls_t, params)` at every executed
    step (the tuple of the players' states after the step, the tuple of the controls
    applied in it, the episode's true parameters), summed over the steps."""
    game = scenario.game()
    cost = game.players[0].cost
    u_cuts = np.cumsum(game.control_dims)[:-1]

    def stage(x_next, u, params):
        return cost(game.split_state(x_next), tuple(jnp.split(u, u_cuts)), params)

    per_step = jax.vmap(jax.vmap(stage, in_axes=(0, 0, None)), in_axes=(0, 0, 0))
    stages = per_step(batch.states[:, 1:], batch.controls, batch.params)
    return np.asarray(jnp.sum(stages, axis=1), dtype=np.float64)


def trial_metrics(
    scenario: AbstractScenario,
    batch: EpisodeBatch,
    *,
    groups: np.ndarray | None = None,
    adapter: StudyAdapter | None = None,
) -> TrialMetrics:
    """Measure every episode (trial) of one planner's `batch`.

    Args:
        scenario: the simulated scenario (its game gives the ego's cost).
        batch: `E` episodes, one per trial, all of one planner.
        groups: `(E,)` group labels of the trials, **from their ground-truth run**
            (`trial_metrics(scenario, gt_batch).group`); `None` computes them from
            `batch` itself, which is right only when `batch` is the GT run
            (`trial_table` gives every planner the GT run's groups in any case).
        adapter: scenario-specific parts (default `adapter_for(scenario)`).

    Returns:
        `TrialMetrics`.
    """
    adapter = adapter_for(scenario) if adapter is None else adapter
    states = np.asarray(batch.states, dtype=np.float64)
    controls = np.asarray(batch.controls, dtype=np.float64)
    n_ep, n_steps = controls.shape[:2]
    ego_xy, opp_xy = adapter.positions(states)
    dist = np.sqrt(np.sum((np.asarray(ego_xy) - np.asarray(opp_xy)) ** 2, axis=-1))
    ego_fail = np.asarray(batch.ego_failures, dtype=bool).sum(axis=1)
    opp_fail = np.asarray(batch.failures, dtype=bool).sum(axis=1)
    code = batch.ego_fallback
    brakes = np.zeros(n_ep, int) if code is None else (np.asarray(code) == 2).sum(axis=1)
    if groups is None:
        groups = adapter.groups(batch)
    groups = np.asarray(groups, dtype=str)
    if groups.shape != (n_ep,):
        raise ValueError(f"trial_metrics: groups must have shape ({n_ep},), got {groups.shape}")
    return TrialMetrics(
        min_distance=dist.min(axis=1),
        ego_cost=ego_realised_cost(scenario, batch),
        steering=np.sum(np.asarray(adapter.steering(controls)) ** 2, axis=1),
        ego_failures=ego_fail.astype(int),
        ego_failure_rate=ego_fail / n_steps,
        opponent_failures=opp_fail.astype(int),
        opponent_failure_rate=opp_fail / n_steps,
        ego_brake_steps=np.asarray(brakes, dtype=int),
        group=groups,
    )
