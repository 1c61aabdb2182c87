"""The persistent XLA compilation cache of the `inverse-games` command and the benches.

Every CLI command compiles the same solver steps as its last run did; JAX can keep those
compiled programs on disk and load them instead (`jax_compilation_cache_dir`). The CLI
turns that on before it compiles anything, in the user's cache folder:

- `$INVERSE_GAMES_COMPILE_CACHE` if set: a folder, or `off` (also `0`, `false`, `no`,
  empty) to turn it off;
- else JAX's own `$JAX_COMPILATION_CACHE_DIR` if set;
- else `$XDG_CACHE_HOME/inverse-games/jax`, by default `~/.cache/inverse-games/jax`.

`--no-compile-cache` on any command turns it off for that run. A plain
`import inverse_games` changes nothing: from Python, call `enable_compile_cache()` (or
set `jax.config.update("jax_compilation_cache_dir", folder)` yourself) before the first
solve. The cache holds compiled programs only, keyed by the program, the JAX version and
the device, so a run computes exactly what it computes without it; it only starts sooner.
"""

from __future__ import annotations

import os
from pathlib import Path

ENV = "INVERSE_GAMES_COMPILE_CACHE"
_OFF = ("", "0", "off", "false", "no")
# Programs that compile in under this many seconds are not worth a disk read.
MIN_COMPILE_S = 0.5


def cache_folder() -> Path | None:
    """The folder the cache would use, or `None` when it is turned off (see the module)."""
    value = os.environ.get(ENV)
    if value is not None:
        return None if value.strip().lower() in _OFF else Path(value).expanduser()
    jax_own = os.environ.get("JAX_COMPILATION_CACHE_DIR")
    if jax_own:
        return Path(jax_own).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base).expanduser() / "inverse-games" / "jax"


def enable_compile_cache(folder: str | Path | None = None) -> Path | None:
    """Keep this process's XLA compilations in `folder` (default `cache_folder()`), and
    let the worker processes it starts do the same (through JAX's environment variables,
    which a fresh process reads when it imports JAX). Returns the folder, or `None` when
    the cache is off or its folder cannot be made (the cache only saves time, so that is
    not an error). Call it before the first compilation: a process that has compiled
    already keeps its setting."""
    import jax

    folder = cache_folder() if folder is None else Path(folder).expanduser()
    if folder is None:
        return None
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    jax.config.update("jax_compilation_cache_dir", str(folder))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", MIN_COMPILE_S)
    os.environ["JAX_COMPILATION_CACHE_DIR"] = str(folder)
    os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = str(MIN_COMPILE_S)
    return folder


def disable_compile_cache() -> None:
    """Turn the cache off for this process and the workers it starts."""
    import jax

    jax.config.update("jax_compilation_cache_dir", None)
    os.environ.pop("JAX_COMPILATION_CACHE_DIR", None)
    os.environ[ENV] = "off"
