"""inverse-games: Bayesian inverse games in JAX.

Layers, bottom up: `solver` (mixed complementarity problems, implicit differentiation),
`games` (Nash problems and trajectory games), `scenarios` (the paper's driving games),
`viz` (pictures) and `cli` (the `inverse-games` command).

`enable_compile_cache()` keeps compiled programs on disk for later processes, as every
`inverse-games` command does, and `use_all_cores()` gives JAX one CPU device per core, so
that batched solves and training use every core (importing the package changes no JAX
setting).
"""

from ._compile_cache import enable_compile_cache
from ._devices import use_all_cores
from .solver import (
    RESULTS,
    DenseStructure,
    KKTStructure,
    MCPSolution,
    SemismoothNewton,
    solve_mcp,
    solve_mcp_batch,
)

__version__ = "0.1.0"

__all__ = [
    "RESULTS",
    "DenseStructure",
    "KKTStructure",
    "MCPSolution",
    "SemismoothNewton",
    "enable_compile_cache",
    "solve_mcp",
    "solve_mcp_batch",
    "use_all_cores",
]
