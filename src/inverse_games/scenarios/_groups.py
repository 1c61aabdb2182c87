"""The paper's grouping of intersection trials into S1, S2 and S3.

The paper ("Monte Carlo Evaluation" of the intersection study) partitions the trials by
the opponent's goal and the initial conditions:

* **S1**: the opponent turns left and reaches the intersection before the ego (the
  ego "must promptly infer the opponent's intent and yield");
* **S2**: the opponent turns left and the ego reaches the intersection first ("and can
  pass comfortably");
* **S3**: the opponent goes straight.

It does not say how "turns left" and "reaches first" are measured; the rule is
`intersection_groups`. "First" is decided by who passes the point where the two cars'
paths cross (`path_crossing_times`), i.e. who goes first through the conflict, which is
what separates "yield" from "pass" in the paper's wording. Entering a box around the
crossing centre (`conflict_entry_times`, `rule="box"`) is kept as an alternative, but it
measures the approach rather than the interaction. Measured on 40 ground-truth left-turn
episodes with ego starts spread evenly over the start range (default `Intersection`):

* box `|x|, |y| <= lane_width / 2`: the opponent's centre entered first in 37 of 40;
  the ego's delay falls linearly with its start (the opponent starts 0.5 from the
  square, the ego 0.48 to 0.73) and changes sign only for starts above y = -0.795;
* the square's south-east quadrant (where the left turn crosses the ego's lane): the
  ego entered first in all 40;
* the path crossing: the opponent passed first in 5 (the ego starting furthest back, where the
  equilibrium has the ego yield) and the ego in 35, by 10.7 steps or more either way
  (the two equilibria are far apart, so the rule is not sensitive to noise). Only this
  one agrees with the paper's reading of S1 as the trials in which the ego must yield.

(The paper's rates fit S1 = 129 and S2 = 580 of its 1500 trials exactly, e.g. 22/129 =
17.05% and 44/580 = 7.59%: about 18% of its left turns are opponent-first. With our
ground-truth equilibria the crossing rule puts fewer there and the box rule far more;
`bench/study_groups.py` reports both.)

A trial's group must be the same for every planner (the planners are compared on the
same trials), so the study assigns it from the trial's ground-truth (GT) run: who passes
first is a property of the initial conditions under the game both cars would play with
full information, not of how a given planner reacted (a planner that yields would
otherwise move its own trial from S2 to S1).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Literal

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Float

from ._intersection import Intersection

if TYPE_CHECKING:  # the batch's type only: simulation is the layer above
    from ..simulation import EpisodeBatch

GROUPS: tuple[str, ...] = ("S1", "S2", "S3")
"""The paper's trial groups, in its order."""

LEFT_TURN = "left turn"
"""Name of the left-turn component of `Intersection.goal_prior`."""


def box_entry_times(xy: Float[np.ndarray, "E S1 2"], half_width: float) -> Float[np.ndarray, " E"]:
    """When each trajectory first enters the square `|x| <= half_width, |y| <= half_width`.

    The position is taken to move on the straight segment between consecutive states
    (states are `dt` apart), and the entry time is where the first segment that meets
    the closed square meets it, found exactly by the slab method: on axis `a` the segment
    `p + s d`, `s in [0, 1]`, is inside for `s` in `[(-h - p_a) / d_a, (h - p_a) / d_a]`
    (sorted; all `s` when `d_a = 0` and `|p_a| <= h`, none when `d_a = 0` and
    `|p_a| > h`), and the segment meets the square where these intervals and `[0, 1]`
    overlap. Sub-step resolution matters: the groups compare two cars' entries, which
    otherwise tie whenever both enter within the same step. A segment that only cuts a
    corner of the square between two outside states counts as an entry.

    Args:
        xy: `(E, S + 1, 2)` positions of one car over `E` episodes.
        half_width: half the side of the square (length units), centred at the origin.

    Returns:
        `(E,)` entry times in simulation steps (row index of `xy`, fractional: multiply
        by `dt` for seconds), `0` for a trajectory starting inside, `inf` for one that
        never enters.
    """
    xy = np.asarray(xy, dtype=np.float64)
    if xy.ndim != 3 or xy.shape[-1] != 2 or xy.shape[1] < 1:
        raise ValueError(f"box_entry_times: need positions (E, S + 1, 2), got {xy.shape}")
    h = float(half_width)
    inside0 = np.all(np.abs(xy[:, 0]) <= h, axis=-1)
    if xy.shape[1] == 1:
        return np.where(inside0, 0.0, np.inf)
    p, d = xy[:, :-1], np.diff(xy, axis=1)  # (E, S, 2): segment start and direction
    with np.errstate(divide="ignore", invalid="ignore"):
        a, b = (-h - p) / d, (h - p) / d
    moving = d != 0
    inside = np.abs(p) <= h
    lo = np.where(moving, np.minimum(a, b), np.where(inside, -np.inf, np.inf))
    hi = np.where(moving, np.maximum(a, b), np.where(inside, np.inf, -np.inf))
    s_lo = np.maximum(np.max(lo, axis=-1), 0.0)
    s_hi = np.minimum(np.min(hi, axis=-1), 1.0)
    hit = s_lo <= s_hi  # (E, S)
    first = np.argmax(hit, axis=1)
    rows = np.arange(xy.shape[0])
    t = first + s_lo[rows, first]
    return np.where(inside0, 0.0, np.where(hit.any(axis=1), t, np.inf))


def _cross(a, b):
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def path_crossing_times(
    a: Float[np.ndarray, "E S1 2"], b: Float[np.ndarray, "E S1 2"]
) -> tuple[Float[np.ndarray, " E"], Float[np.ndarray, " E"]]:
    """When two cars pass the point where their paths cross.

    Each path is the polyline through a car's positions (straight segments between
    consecutive states). Segments `p + s r` (of `a`) and `q + u w` (of `b`) cross where
    `s = (q - p) x w / (r x w)` and `u = (q - p) x r / (r x w)` both lie in `[0, 1]`
    (`x` the 2-D cross product); parallel segments (`r x w = 0`, including a standing
    car's zero-length ones) are taken not to cross. Of several crossings, the first
    along `a`'s path is used.

    Args:
        a, b: `(E, S + 1, 2)` positions of the two cars over `E` episodes.

    Returns:
        `(t_a, t_b)`, each `(E,)`: the times (simulation steps, fractional) at which `a`
        and `b` are at the crossing point; both `inf` where the paths do not cross.
    """
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if a.shape != b.shape or a.ndim != 3 or a.shape[-1] != 2:
        raise ValueError(
            f"path_crossing_times: need two (E, S + 1, 2) arrays, got {a.shape}, {b.shape}"
        )
    t_a, t_b = np.full(a.shape[0], np.inf), np.full(a.shape[0], np.inf)
    steps = np.arange(a.shape[1] - 1)
    for e in range(a.shape[0]):  # (S, S) segment pairs per episode: bounded memory
        p, r = a[e, :-1, None], np.diff(a[e], axis=0)[:, None]
        q, w = b[e, None, :-1], np.diff(b[e], axis=0)[None]
        den, qp = _cross(r, w), q - p
        with np.errstate(divide="ignore", invalid="ignore"):
            s, u = _cross(qp, w) / den, _cross(qp, r) / den
        hit = (den != 0) & (s >= 0) & (s <= 1) & (u >= 0) & (u <= 1)
        if hit.any():
            ta = np.where(hit, steps[:, None] + s, np.inf)
            i, j = np.unravel_index(np.argmin(ta), ta.shape)
            t_a[e], t_b[e] = ta[i, j], j + u[i, j]
    return t_a, t_b


def conflict_entry_times(
    scenario: Intersection, batch: EpisodeBatch
) -> tuple[Float[np.ndarray, " E"], Float[np.ndarray, " E"]]:
    """`(ego, opponent)` times (simulation steps, fractional) at which each car's centre
    first enters the crossing of the two roads, the square `|x|, |y| <= lane_width / 2`
    (`box_entry_times`); `inf` if it never does."""
    states = np.asarray(batch.states, dtype=np.float64)
    nx0 = scenario.game().state_dims[0]
    h = scenario.lane_width / 2
    return box_entry_times(states[..., 0:2], h), box_entry_times(states[..., nx0 : nx0 + 2], h)


def turns_left(scenario: Intersection, params) -> np.ndarray:
    """`(E,)` whether each episode's true opponent goal (`scenario.truth`) belongs to
    the "left turn" component of `scenario.goal_prior`: the component with the larger
    weighted density at the goal (`GoalMixture.component`, the same assignment as
    `inverse_games.inference.mode_mass`). Why this rule: the goals are drawn from that
    mixture, so its own classification recovers the intent the goal was drawn for (the
    components are about 10 standard deviations apart, and clamping to the goal box
    keeps samples on their side), and it needs no threshold of our own."""
    prior = scenario.goal_prior
    if LEFT_TURN not in prior.names:
        raise ValueError(
            f"turns_left: the goal prior has no {LEFT_TURN!r} component (has {prior.names})"
        )
    goals = jax.vmap(scenario.truth)(params)
    comp = jax.vmap(prior.component)(jnp.asarray(goals))
    return np.asarray(comp) == prior.names.index(LEFT_TURN)


def intersection_groups(
    scenario: Intersection, batch: EpisodeBatch, *, rule: Literal["crossing", "box"] = "crossing"
) -> np.ndarray:
    """`(E,)` group labels `"S1"`, `"S2"`, `"S3"` of the episodes of `batch`, which is
    meant to be the **ground-truth run** of the trials (see the module: every planner's
    run of a trial gets the group of its GT run).

    Rule:

    1. "Turns left" is decided from the true opponent goal (`turns_left`: the goal
       prior's "left turn" component has the larger weighted density there). Otherwise
       the trial is **S3** (whatever the timing).
    2. For a left-turning opponent, the time each car reaches the conflict is compared:
       with `rule="crossing"` (default) the time it passes the point where the two
       paths cross (`path_crossing_times`, sub-step exact); with `rule="box"` the time
       its centre enters the square `|x|, |y| <= lane_width / 2` around the centre of
       the crossing (`conflict_entry_times`). The trial is **S2** if the ego is there
       strictly earlier than the opponent, **S1** otherwise.

    Fallback: a tie (equal times; with `"crossing"` also paths that never cross, e.g.
    when the ego stops short of the opponent's path; with `"box"` neither car entering,
    and an ego that enters while the opponent never does is S2) counts as **S1**: S2 is
    the group in which the ego has a timing advantage, and a tie is none; it also keeps
    doubtful left-turn trials in the safety-critical group rather than crediting them
    to the easy one.
    """
    if not all(hasattr(scenario, a) for a in ("goal_prior", "lane_width")):
        raise TypeError(
            "intersection_groups: needs an intersection (the goal prior and lane width of "
            f"`Intersection`), got {type(scenario).__name__}"
        )
    if rule == "crossing":
        states = np.asarray(batch.states, dtype=np.float64)
        nx0 = scenario.game().state_dims[0]
        ego, opp = path_crossing_times(states[..., 0:2], states[..., nx0 : nx0 + 2])
    elif rule == "box":
        ego, opp = conflict_entry_times(scenario, batch)
    else:
        raise ValueError(f"intersection_groups: rule must be 'crossing' or 'box', got {rule!r}")
    left = turns_left(scenario, batch.params)
    return np.where(~left, "S3", np.where(ego < opp, "S2", "S1"))
