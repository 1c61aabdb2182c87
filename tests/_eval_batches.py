"""Hand-built `EpisodeBatch`es for the evaluation tests (no simulation: the metrics only
read the arrays, so the trajectories need not obey the dynamics)."""

import jax.numpy as jnp
import numpy as np

from inverse_games.simulation import EpisodeBatch


def build_batch(
    states, controls, goals, *, failures=None, ego_failures=None, ego_fallback=None
) -> EpisodeBatch:
    """`EpisodeBatch` from `(E, S + 1, nx)` states, `(E, S, nu)` controls and `(E, 2, 2)`
    goals; failure flags default to none."""
    states = jnp.asarray(np.asarray(states, dtype=np.float64))
    controls = jnp.asarray(np.asarray(controls, dtype=np.float64))
    n_ep, n_steps = controls.shape[:2]
    none = np.zeros((n_ep, n_steps), bool)
    return EpisodeBatch(
        states=states,
        controls=controls,
        params=jnp.asarray(np.asarray(goals, dtype=np.float64)),
        failures=jnp.asarray(none if failures is None else failures),
        ego_failures=jnp.asarray(none if ego_failures is None else ego_failures),
        rescued=jnp.asarray(none),
        iterations=jnp.zeros((n_ep, n_steps), jnp.int32),
        plans=None,
        ego_fallback=None if ego_fallback is None else jnp.asarray(ego_fallback, jnp.int8),
    )


def car_states(ego_xy, opp_xy):
    """`(E, S + 1, 8)` joint intersection states from `(E, S + 1, 2)` positions (speed
    and heading are irrelevant to the metrics: zero speed, north / south headings)."""
    ego_xy, opp_xy = np.asarray(ego_xy, float), np.asarray(opp_xy, float)
    zeros = np.zeros(ego_xy.shape[:-1] + (1,))
    return np.concatenate(
        [ego_xy, zeros, zeros + np.pi / 2, opp_xy, zeros, zeros - np.pi / 2], axis=-1
    )
