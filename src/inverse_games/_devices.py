"""One JAX device per CPU core, so that batched solves and training use every core.

JAX gives a CPU one device, and one batched solve then runs on one core (jaxlib splits
only its LAPACK calls over more). With `n` host devices, `solve_games(devices=...)`,
`solve_mcp_batch(devices=...)` and training split a batch into `n` work queues, one per
core: 1.9 times the intersection games per second and 2.2 times the training steps per
second on 2 cores (bench/results/scale.json).

The device count is fixed when JAX starts its CPU backend, so it must be set first:
`use_all_cores()` does that (`jax.config.update("jax_num_cpu_devices", n)`), and every
`inverse-games` command calls it before anything runs. A plain `import inverse_games`
changes nothing. `$INVERSE_GAMES_CPU_DEVICES` overrides the count (`1`: one device), and an
`--xla_force_host_platform_device_count` already in `$XLA_FLAGS` is left to JAX.
"""

from __future__ import annotations

import os

import jax

ENV = "INVERSE_GAMES_CPU_DEVICES"
_XLA_FLAG = "--xla_force_host_platform_device_count"


def core_count() -> int:
    """Cores this process may run on (its CPU affinity, else the machine's)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def use_all_cores(count: int | None = None) -> int:
    """Give JAX one CPU device per core (or `count`); returns the count asked for.

    Call it before the first JAX computation. Afterwards the backend exists and JAX
    refuses the change: that raises `RuntimeError` naming the fix. `count=None` reads
    `$INVERSE_GAMES_CPU_DEVICES`, else uses `core_count()`.
    """
    if _XLA_FLAG in os.environ.get("XLA_FLAGS", ""):
        return -1  # the user's own XLA flag decides
    if count is None:
        raw = os.environ.get(ENV, "").strip()
        if raw:
            try:
                count = int(raw)
            except ValueError:
                raise ValueError(f"${ENV} must be a whole number of devices, got {raw!r}") from None
        else:
            count = core_count()
    if count < 1:
        raise ValueError(f"use_all_cores: the device count must be >= 1, got {count}")
    try:
        jax.config.update("jax_num_cpu_devices", int(count))
    except RuntimeError as err:
        raise RuntimeError(
            "use_all_cores() must run before the first JAX computation (JAX has already "
            "started its CPU backend with its device count); call it right after the "
            f"imports ({err})"
        ) from None
    return int(count)


def check_devices(devices, where: str) -> tuple[jax.Device, ...] | None:
    """The devices a batch of work is split over, checked: the one meaning of `devices=`
    everywhere in the library.

    `None` (the default everywhere) is the default device, no splitting. A sequence of
    `jax.Device` (for example `jax.devices()`, after `use_all_cores()` on a CPU) splits
    the work over them; a single device is the same as `None`. Anything else, an empty
    sequence or a device listed twice raises naming `where` (the argument's owner)."""
    if devices is None:
        return None
    if isinstance(devices, jax.Device):
        devices = (devices,)
    try:
        devices = tuple(devices)
    except TypeError:
        devices = (devices,)
    if not devices or not all(isinstance(d, jax.Device) for d in devices):
        raise TypeError(
            f"{where}: devices must be None or a non-empty sequence of jax.Device (for "
            f"example jax.devices()), got {devices!r}"
        )
    if len({(d.platform, d.id) for d in devices}) != len(devices):
        raise ValueError(f"{where}: devices lists a device twice: {devices!r}")
    return devices if len(devices) > 1 else None
