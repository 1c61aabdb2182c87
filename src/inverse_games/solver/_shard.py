"""A batch of MCPs split over devices: one work queue per device (`jax.shard_map`).

Each device takes a contiguous block of the batch (padded with copies of the last member
to a multiple of the device count) and runs its own `iterate_queue` on it, so a device
whose members converge early does not wait for the other's at every iteration, and no
collective runs inside the loop. On CPU host devices the structure's factorisations run
member by member (`linalg="sequential"`, see `_linalg`): jaxlib's batched LAPACK kernels
deadlock when several device programs hold the intra-op threads they wait for.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, PartitionSpec

from .._devices import check_devices

_AXIS = "batch"


def batch_mesh(devices: Sequence[jax.Device] | None) -> Mesh | None:
    """A one-axis mesh over `devices`, or `None` for `None` or one device (no sharding;
    `check_devices`)."""
    devices = check_devices(devices, "devices")
    if devices is None:
        return None
    return Mesh(np.array(devices), (_AXIS,))


def for_mesh(structure, mesh: Mesh):
    """The structure as a sharded batch needs it: member-by-member factorisations on CPU."""
    if any(d.platform == "cpu" for d in mesh.devices.flat) and structure.linalg != "sequential":
        return dataclasses.replace(structure, linalg="sequential")
    return structure


def pad_batch(tree, n_batch: int, n_devices: int):
    """Pad every leaf's leading axis to a multiple of `n_devices` (copies of the last)."""
    pad = (-n_batch) % n_devices
    if pad == 0:
        return tree
    return jax.tree_util.tree_map(
        lambda a: jnp.concatenate([a, jnp.repeat(a[-1:], pad, axis=0)]), tree
    )


def shard_over_batch(fn, mesh: Mesh, replicated, batched):
    """`fn(replicated, batched)` with `batched` split over the mesh's one axis.

    `replicated` and `batched` are pytrees; their non-array leaves are static. Every
    array leaf of `batched` has the (padded) batch as its leading axis; the output's
    leaves are batched along their leading axis.
    """
    rep_dyn, rep_static = eqx.partition(replicated, eqx.is_array)
    bat_dyn, bat_static = eqx.partition(batched, eqx.is_array)

    def body(rep_dyn, bat_dyn):
        return fn(eqx.combine(rep_dyn, rep_static), eqx.combine(bat_dyn, bat_static))

    spec = PartitionSpec(_AXIS)
    # check_vma=False: the solver's loops mix per-device and replicated carries, which the
    # varying-axis checker would make us annotate everywhere; the specs are exact anyway.
    return jax.shard_map(
        body,
        mesh=mesh,
        in_specs=(PartitionSpec(), spec),
        out_specs=spec,
        check_vma=False,
    )(rep_dyn, bat_dyn)
