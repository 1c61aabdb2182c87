"""The package's private names the bench scripts use, imported in this one place.

None of them has a public equivalent today (bench/README.md lists them for export);
when one is exported or moves, only this file changes.
"""

from inverse_games import _devices  # ENV and core_count: the CPU device count's switch
from inverse_games.inference.reference._metrics import components
from inverse_games.inference.training._train_setup import _setup, fresh_state, load_state
from inverse_games.inference.training._train_steps import (
    _batch,
    _train_step,
    build_optimizer,
    learning_rate,
    training_devices,
)
from inverse_games.scenarios._intersection import _GoalCost, _Separation

__all__ = [
    "_GoalCost",
    "_Separation",
    "_batch",
    "_devices",
    "_setup",
    "_train_step",
    "build_optimizer",
    "components",
    "fresh_state",
    "learning_rate",
    "load_state",
    "training_devices",
]
