"""The solver's dense factorisations, batched or one member at a time.

Under `jax.vmap`, `jax.scipy.linalg`'s factorisations become one batched LAPACK call,
which jaxlib splits over the CPU client's intra-op threads. That is the fastest way for
one device. It deadlocks when a batch is sharded over several CPU devices: each device's
program holds one of those threads while its batched call waits for the others (seen as
a solve that hangs idle from about 60 unknowns on, with both threads blocked in
`ParallelBatchMap`). The sequential forms map over the batch with a loop of unbatched
calls instead (`jax.custom_batching.sequential_vmap`), so every device runs its own
members on its own thread. On one device they are about 10% slower (174 against 193
intersection games/s, 2 cores), so they are used only for sharded CPU batches.

The sequential forms support forward-mode derivatives, which is all the solver needs:
its factorisations act on primal values (the implicit tangents go through
`lax.custom_linear_solve`, whose transpose calls the transposed solve directly).
"""

from __future__ import annotations

import jax.scipy.linalg as jsl
from jax.custom_batching import sequential_vmap

# "batched" (one vmapped LAPACK call) or "sequential" (a loop of unbatched calls).
MODES = ("batched", "sequential")


def _lu_factor(a):
    return jsl.lu_factor(a)


def _lu_solve(lu, piv, b):
    return jsl.lu_solve((lu, piv), b, trans=0)


def _lu_solve_t(lu, piv, b):
    return jsl.lu_solve((lu, piv), b, trans=1)


def _cho_solve(a, b):
    return jsl.cho_solve(jsl.cho_factor(a), b)


_SEQUENTIAL = {
    "lu_factor": sequential_vmap(_lu_factor),
    "lu_solve": sequential_vmap(_lu_solve),
    "lu_solve_t": sequential_vmap(_lu_solve_t),
    "cho_solve": sequential_vmap(_cho_solve),
}
_BATCHED = {
    "lu_factor": _lu_factor,
    "lu_solve": _lu_solve,
    "lu_solve_t": _lu_solve_t,
    "cho_solve": _cho_solve,
}


def _table(mode: str) -> dict:
    return _SEQUENTIAL if mode == "sequential" else _BATCHED


def lu_factor(a, mode: str):
    """`(lu, piv)` of a square matrix."""
    return _table(mode)["lu_factor"](a)


def lu_solve(lu: tuple, b, mode: str, *, trans: int = 0):
    """Solve `A x = b` (`trans=1`: `A^T x = b`) for a vector `b` from `lu_factor(A)`."""
    fn = _table(mode)["lu_solve_t" if trans else "lu_solve"]
    return fn(lu[0], lu[1], b[:, None])[:, 0]


def cho_solve(a, b, mode: str):
    """Solve `A x = b` for a symmetric positive definite `A` and a vector `b`."""
    return _table(mode)["cho_solve"](a, b[:, None])[:, 0]
