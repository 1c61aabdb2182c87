"""Planning with a belief: hypotheses from posterior samples (more to come: contingency
games and the paper's planners, issue 9)."""

from ._kmeans import Clusters, kmeans

__all__ = ["Clusters", "kmeans"]
