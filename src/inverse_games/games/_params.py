"""Game parameters: array-like leaves as arrays (`as_param_arrays`), and the shapes a game
declares for them (`TrajectoryGame.param_spec`), checked by `solve_game` / `solve_games`.

Why declare shapes: JAX clamps out-of-range indices and broadcasts, so a cost written for
goals `(2, 2)` also runs on `(2,)`, `(3,)` or `(8,)` params, and the solve "converges" on
another game. A declared spec is checked on shapes only, so also under `jax.jit` and
`jax.vmap` (at trace time, where only shapes are known), before anything is solved or
compiled. Values a spec constrains (a contingency game's weights and risk) raise where
they are concrete; traced ones that are invalid are made NaN, so the solver reports
`RESULTS.invalid_input` for them as for NaN parameters.
"""

from __future__ import annotations

import abc

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import PyTree

# Hypothesis weights must sum to one within this (relative to the sum, one); at least a
# few ulps of the weights' dtype (a normalisation in half precision is not exact).
WEIGHT_SUM_RTOL = 1e-6


def _is_number_list(x) -> bool:
    """A (nested) plain list or tuple of numbers, such as `[[0.15, 0.5], [0.1, -0.2]]`
    (named tuples and other containers are pytree structure, not arrays)."""
    if type(x) not in (list, tuple) or len(x) == 0:
        return False
    return all(
        _is_number_list(v)
        or (isinstance(v, int | float | np.number) and not isinstance(v, bool | np.bool_))
        for v in x
    )


def as_param_arrays(params: PyTree, where: str = "solve_game") -> PyTree:
    """`params` with its array-like leaves as JAX arrays: plain lists and tuples of numbers
    (floating point), numpy arrays and Python floats. Without this a list's numbers would
    be separate static leaves and a user's cost would meet a Python list inside a trace."""

    def convert(x):
        if _is_number_list(x):
            try:
                array = np.asarray(x, dtype=float)
            except ValueError:
                raise ValueError(
                    f"{where}: params entry {x!r} is a ragged list, not an array"
                ) from None
            return jnp.asarray(array, dtype=jnp.result_type(float))
        if isinstance(x, np.ndarray | np.generic) and not isinstance(x, np.bool_):
            return jnp.asarray(x)
        if isinstance(x, float):
            return jnp.asarray(x, dtype=jnp.result_type(float))
        return x

    return jax.tree_util.tree_map(convert, params, is_leaf=_is_number_list)


def _shape(x) -> tuple[int, ...]:
    return tuple(int(d) for d in np.shape(x))


def _is_traced(x) -> bool:
    return isinstance(x, jax.core.Tracer)


def _expect_shape(where: str, name: str, x, lead: tuple[int, ...], shape: tuple[int, ...]):
    if _shape(x) != lead + shape:
        note = f" (leading axes {lead}, then {shape})" if lead else ""
        raise ValueError(f"{where}: {name} has shape {_shape(x)}, expected {lead + shape}{note}")


class AbstractParamSpec(eqx.Module):
    """What a game's params must look like (`TrajectoryGame.param_spec`).

    `check_shapes` raises a ValueError naming the argument, the expected and the given
    shape (shapes only: it runs at trace time); `check_values` returns the params, raising
    on invalid concrete values of one solve and making invalid traced (or batched) ones
    NaN. Subclasses hold static fields only (the spec is part of the game's hash)."""

    @abc.abstractmethod
    def check_shapes(
        self, params: PyTree, where: str, lead: tuple[int, ...] = (), name: str = "params"
    ) -> None:
        """Raise unless every leaf of `params` has the shape `lead + declared`."""

    def check_values(self, params: PyTree, where: str, batched: bool = False) -> PyTree:
        return params

    def check(self, params: PyTree, where: str, batch: int | None = None) -> PyTree:
        """Shapes (after a leading batch axis of `batch` members, if given), then values."""
        self.check_shapes(params, where, () if batch is None else (batch,))
        return self.check_values(params, where, batched=batch is not None)


class ParamSpec(AbstractParamSpec):
    """Declared params of a fixed pytree structure and leaf shapes (dtypes are free).

    Build it with `ParamSpec.like(example)`, `example` any pytree of arrays or
    `jax.ShapeDtypeStruct`s; `TrajectoryGame(param_spec=(2, 2))` is one array `(2, 2)`.
    """

    treedef: jax.tree_util.PyTreeDef = eqx.field(static=True)
    shapes: tuple[tuple[int, ...], ...] = eqx.field(static=True)

    @classmethod
    def like(cls, example: PyTree) -> ParamSpec:
        leaves, treedef = jax.tree_util.tree_flatten(as_param_arrays(example, "ParamSpec"))
        return cls(treedef=treedef, shapes=tuple(_shape(a) for a in leaves))

    def describe(self, lead: tuple[int, ...] = ()) -> str:
        return str(jax.tree_util.tree_unflatten(self.treedef, [lead + s for s in self.shapes]))

    def check_shapes(self, params, where, lead=(), name="params"):
        leaves, treedef = jax.tree_util.tree_flatten_with_path(params)
        if treedef != self.treedef:
            given = jax.tree_util.tree_map(_shape, params)
            raise ValueError(
                f"{where}: {name} has the structure and shapes {given}, expected "
                f"{self.describe(lead)}"
            )
        for (path, leaf), shape in zip(leaves, self.shapes, strict=True):
            _expect_shape(where, name + jax.tree_util.keystr(path), leaf, lead, shape)


def as_param_spec(spec) -> AbstractParamSpec | None:
    """`TrajectoryGame.param_spec` from what a game declares: `None` (nothing checked),
    a spec, a shape tuple (one array), or an example pytree of params."""
    if spec is None or isinstance(spec, AbstractParamSpec):
        return spec
    if isinstance(spec, tuple) and all(
        isinstance(d, int | np.integer) and not isinstance(d, bool) for d in spec
    ):
        if any(d < 0 for d in spec):
            raise ValueError(f"param_spec: a shape has non-negative sizes, got {spec}")
        return ParamSpec.like(jax.ShapeDtypeStruct(tuple(int(d) for d in spec), float))
    return ParamSpec.like(spec)


class ContingencySpec(AbstractParamSpec):
    """`ContingencyParams` of `K = hypotheses`: weights `(K,)`, non-negative and summing
    to one; every leaf of `params` `(K, ...)` (`(K,) + base` where the base game declares
    its params); `risk` `None` or a scalar `>= 0`."""

    hypotheses: int = eqx.field(static=True)
    base: AbstractParamSpec | None = None

    def check_shapes(self, params, where, lead=(), name="params"):
        from ._contingency import ContingencyParams  # _contingency imports this module

        if not isinstance(params, ContingencyParams):
            raise ValueError(
                f"{where}: {name} of a contingency game must be ContingencyParams, got "
                f"{type(params).__name__}"
            )
        K = self.hypotheses
        _expect_shape(where, f"{name}.weights", params.weights, lead, (K,))
        for path, leaf in jax.tree_util.tree_leaves_with_path(params.params):
            shape = _shape(leaf)
            if shape[: len(lead) + 1] != lead + (K,):
                raise ValueError(
                    f"{where}: {name}.params{jax.tree_util.keystr(path)} has shape {shape}, "
                    f"expected a leading axis of K = {K} hypotheses"
                    + (f" after the batch axis of {lead[0]}" if lead else "")
                )
        if self.base is not None:
            self.base.check_shapes(params.params, where, lead + (K,), f"{name}.params")
        if params.risk is not None:
            _expect_shape(where, f"{name}.risk", params.risk, lead, ())

    def check_values(self, params, where, batched=False):
        w, risk = params.weights, params.risk
        if not batched:  # concrete values of one solve: precise errors
            if not _is_traced(w):
                _check_weights(np.asarray(w), where)
            if risk is not None and not _is_traced(risk):
                r = float(np.asarray(risk))
                if not (np.isfinite(r) and r >= 0):
                    raise ValueError(f"{where}: params.risk must be finite and >= 0, got {r}")
            if not (_is_traced(w) or _is_traced(risk)):
                return params
        ok = _valid_weights(w)
        if risk is not None:
            ok = ok & jnp.isfinite(risk) & (risk >= 0)
        if not any(_is_traced(x) for x in (w, risk, ok)) and bool(np.all(ok)):
            return params  # a concrete batch, all valid: unchanged
        # Invalid members get NaN weights: the solver flags them `invalid_input`.
        bad = jnp.where(ok[..., None], w, jnp.nan)
        return eqx.tree_at(lambda c: c.weights, params, bad)


def _sum_tolerance(dtype, k: int) -> float:
    eps = float(np.finfo(dtype).eps) if jnp.issubdtype(dtype, jnp.floating) else 0.0
    return max(WEIGHT_SUM_RTOL, 4 * k * eps)


def _valid_weights(w):
    w = jnp.asarray(w)
    tol = _sum_tolerance(w.dtype, w.shape[-1])
    total = jnp.sum(w, axis=-1)
    finite = jnp.all(jnp.isfinite(w), axis=-1)
    return finite & jnp.all(w >= 0, axis=-1) & (jnp.abs(total - 1.0) <= tol)


def _check_weights(w: np.ndarray, where: str) -> None:
    if not np.isfinite(w).all():
        raise ValueError(f"{where}: params.weights contains NaN or inf: {w.tolist()}")
    if (w < 0).any():
        raise ValueError(f"{where}: params.weights must be non-negative, got {w.tolist()}")
    tol = _sum_tolerance(w.dtype, w.shape[-1])
    if not abs(float(w.sum()) - 1.0) <= tol:
        raise ValueError(
            f"{where}: params.weights must sum to 1 (within {tol:.0e}), got {w.tolist()} "
            f"(sum {float(w.sum())!r})"
        )
