"""One of two local processes of `jax.distributed` (tests/test_distributed.py): each
owns one CPU device, they agree on the global device list, and a sum over a batch sharded
across both processes comes back the same in each. Prints one JSON line.

Usage: python tests/_distributed.py PORT PROCESS_ID
"""

import json
import sys

import jax

port, pid = int(sys.argv[1]), int(sys.argv[2])
jax.config.update("jax_cpu_collectives_implementation", "gloo")
jax.distributed.initialize(
    coordinator_address=f"127.0.0.1:{port}", num_processes=2, process_id=pid,
    initialization_timeout=60,
)  # fmt: skip
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from jax.sharding import Mesh, NamedSharding, PartitionSpec  # noqa: E402

mesh = Mesh(np.array(jax.devices()), ("batch",))
sharding = NamedSharding(mesh, PartitionSpec("batch"))
# Each process holds its own half of the batch: rows 4 pid .. 4 pid + 3 of arange(8).
local = np.arange(4 * pid, 4 * pid + 4, dtype=np.float32)[:, None] * np.ones((1, 3), np.float32)
x = jax.make_array_from_process_local_data(sharding, local, (8, 3))
total = jax.jit(lambda a: jnp.sum(a**2), out_shardings=NamedSharding(mesh, PartitionSpec()))(x)
print(json.dumps({
    "process": jax.process_index(), "processes": jax.process_count(),
    "global_devices": len(jax.devices()), "local_devices": len(jax.local_devices()),
    "total": float(total),
}))  # fmt: skip
jax.distributed.shutdown()
