"""What the simulator and the datasets need to know about a scenario.

A scenario is an `eqx.Module` holding all its numbers, which builds its game and samples
episodes. A user defines a new one by subclassing `AbstractScenario`; nothing in the
simulator or the dataset code changes. What the planning study measures
(`agent_positions`, `ego_steering`, `trial_groups`) and how the figures draw it (`view`)
are hooks with plain defaults, so a new scenario also runs through
`inverse_games.evaluation` and `inverse_games.viz`; a scenario overrides them to say more.
"""

from __future__ import annotations

import abc
from typing import TYPE_CHECKING, ClassVar, Literal

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, PRNGKeyArray, PyTree

from ..games import Trajectory, TrajectoryGame

if TYPE_CHECKING:  # the simulator imports the scenarios
    from ..simulation import EpisodeBatch


class AbstractScenario(eqx.Module):
    """Interface of a scenario (player 0 is the ego, player 1 the opponent).

    Subclasses provide `name`, `horizon`, `episode_steps`, `game`, `sample_episode`,
    `observe` and `truth`; `brake` has a default. An optional field `sensor_noise` (the
    standard deviation of Gaussian noise on the observations, in their units) is the
    noise datasets are generated with by default (0 without it). A belief model
    (`inverse_games.inference`) also needs `hidden_box` and `with_hidden` (which hidden
    parameters it infers, and how they enter the game); `hidden_prior` and
    `hidden_names` are for evaluation and plots.
    """

    name: eqx.AbstractClassVar[str]
    horizon: eqx.AbstractVar[int]
    episode_steps: eqx.AbstractVar[int]
    view: ClassVar[Literal["plain", "road", "lane"]] = "plain"
    """How `inverse_games.viz` draws the scenario's episodes and hidden parameter:
    `"plain"` (default, any scenario): every state component of both players over the
    steps, the hidden parameter as a histogram (1-D) or a scatter over `hidden_box`;
    `"road"`: the intersection from above (`Intersection`'s geometry fields); `"lane"`:
    the highway's lane and speeds (`Highway`'s)."""

    @abc.abstractmethod
    def game(self) -> TrajectoryGame:
        """The game every agent plays, parameterised by the scenario's `params`."""

    @abc.abstractmethod
    def sample_episode(self, *, key: PRNGKeyArray) -> tuple[Float[Array, " nx"], PyTree]:
        """Joint initial state and the true game parameters of one episode."""

    @abc.abstractmethod
    def observe(self, states: Float[Array, "W nx"]) -> Float[Array, "W k"]:
        """Observation of each joint state of a window (e.g. the opponent's pose)."""

    @abc.abstractmethod
    def truth(self, params: PyTree) -> Float[Array, " d"]:
        """The hidden quantity to infer (e.g. the opponent goal), for evaluation only."""

    # ---- what a belief model needs ---------------------------------------------------------
    @property
    def hidden_box(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """`(lower, upper)` bounds of the hidden parameter `truth(params)` (`d` numbers
        each): a decoder squashes its output into this box."""
        raise NotImplementedError(
            f"{type(self).__name__} does not define `hidden_box` (the bounds of the hidden "
            "parameter), which inference needs"
        )

    def with_hidden(self, known: Float[Array, " P"], hidden: Float[Array, " d"]) -> PyTree:
        """Game parameters for one window: the episode's flat parameters `known` (as the
        dataset stores them, `(P,)`) with their hidden part replaced by `hidden` `(d,)`.
        The hidden part of `known` must not influence the result (it is the truth)."""
        raise NotImplementedError(
            f"{type(self).__name__} does not define `with_hidden` (how a hidden parameter "
            "enters the game), which inference needs"
        )

    @property
    def hidden_prior(self):
        """The prior the scenario samples hidden parameters from (a `GoalMixture`), for
        evaluation against the learned prior; `None` if it has no closed form."""
        return None

    @property
    def hidden_names(self) -> tuple[str, ...]:
        """Axis labels of the hidden parameter's components (with units)."""
        lo, _ = self.hidden_box
        return tuple(f"hidden[{i}]" for i in range(len(lo)))

    def admissible(self, trajectory: Trajectory, params: PyTree) -> Bool[Array, ""]:
        """Equilibrium selection under restarts: whether a solution that the solver found
        only after restarting a stalled solve may be adopted. A restart can land on
        another equilibrium than the one the receding-horizon warm start tracks; the
        simulator keeps the tracked one whenever it converges and adopts a restart's only
        if this holds (by default always; `Intersection` rejects predicted collisions).
        """
        return jnp.ones((), bool)

    @property
    def reference_threshold(self) -> tuple[float, str] | None:
        """The collision threshold of the paper's rule (the smallest ground-truth minimum
        distance) measured once on a large reference set of trials, and where it comes
        from in words; `None` (default) when the scenario stores none. Studies use it by
        default (`StudyConfig.threshold = "reference"`): the rule applied to a study's
        own few trials gives a threshold that moves with them."""
        return None

    # ---- what the planning study measures (inverse_games.evaluation) ---------------------
    def agent_positions(
        self, states: Float[np.ndarray, "... nx"]
    ) -> tuple[Float[np.ndarray, "... k"], Float[np.ndarray, "... k"]]:
        """`(ego, opponent)` positions (length units) in joint states, whose distance is
        the study's safety measure. Default: the first half of each of the two players'
        state blocks (a double integrator's `(p, v)`, a bicycle's `(px, py, v,
        heading)`); both halves must have the same size."""
        dims = self.game().state_dims
        k0, k1 = max(1, dims[0] // 2), max(1, dims[1] // 2)
        if k0 != k1:
            raise ValueError(
                f"{type(self).__name__}.agent_positions: the players' state blocks {dims[:2]} "
                "give positions of different sizes; override agent_positions"
            )
        return states[..., :k0], states[..., dims[0] : dims[0] + k1]

    def ego_steering(self, controls: Float[np.ndarray, "... nu"]) -> Float[np.ndarray, "..."]:
        """The ego's steering at every step, whose squares summed over an episode are the
        study's comfort measure (`TrialMetrics.steering`). Default: the norm of the
        ego's whole control vector (its control effort)."""
        nu0 = self.game().control_dims[0]
        return np.sqrt(np.sum(np.asarray(controls)[..., :nu0] ** 2, axis=-1))

    def trial_groups(self, batch: EpisodeBatch) -> np.ndarray:
        """`(E,)` group labels (strings) of the study's trials, from their ground-truth
        run `batch` (each planner's run of a trial gets its GT run's group). Default:
        one group, `"all"`."""
        return np.full(np.shape(batch.states)[0], "all")

    def brake(self, state: Float[Array, " nx"]) -> Float[Array, " nu"]:
        """Joint controls applied by an agent whose solve failed and who has no previous
        plan left: by default zero controls (coasting)."""
        game = self.game()
        return jnp.zeros((sum(game.control_dims),), dtype=state.dtype)

    def sample_episodes(self, keys: PRNGKeyArray) -> tuple[Array, PyTree]:
        """`sample_episode` vmapped over a batch of keys."""
        return jax.vmap(lambda k: self.sample_episode(key=k))(keys)


def flat_params(params: PyTree) -> Float[Array, "E P"]:
    """`(E, P)` flat game parameters of a batch: every leaf flattened per episode and the
    leaves concatenated in pytree order. This is the layout the datasets store and the
    `known` argument of `AbstractScenario.with_hidden`."""
    leaves = jax.tree_util.tree_leaves(params)
    return jnp.concatenate([jnp.reshape(jnp.asarray(p), (len(p), -1)) for p in leaves], axis=1)
