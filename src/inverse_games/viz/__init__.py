"""Pictures: roads, trajectories, equilibria, episodes, camera frames, priors and learned
beliefs."""

from ._belief import (
    plot_densities_1d,
    plot_learned_prior,
    plot_learning_curve,
    plot_likelihood_landscape,
    plot_posterior_snapshots,
)
from ._episode import animate_episode, plot_episode, plot_goal_prior
from ._intersection import draw_road, plot_equilibria
from ._multimodal import plot_frames, plot_image_fit, plot_multimodal_posterior

__all__ = [
    "animate_episode",
    "draw_road",
    "plot_densities_1d",
    "plot_episode",
    "plot_equilibria",
    "plot_frames",
    "plot_goal_prior",
    "plot_image_fit",
    "plot_learned_prior",
    "plot_learning_curve",
    "plot_likelihood_landscape",
    "plot_multimodal_posterior",
    "plot_posterior_snapshots",
]
