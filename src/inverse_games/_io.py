"""Files: atomic writing (a temporary name in the target folder, then a rename), atomic
JSON, and SHA-256 digests of files and bytes."""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path next to `path`; on success it is renamed onto `path`.

    A crash or an exception leaves `path` untouched and removes the temporary file, so
    readers never see half a file. The file gets the usual permissions (0666 & ~umask)
    rather than mkstemp's 0600.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # Hidden name that keeps the extension (writers such as PIL pick the format by it).
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.tmp-", suffix=path.suffix)
    os.close(fd)
    try:
        yield Path(tmp)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def sha256_file(path: str | os.PathLike) -> str:
    """The SHA-256 hex digest of a file, read in 1 MiB blocks."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def sha256_bytes(data: bytes) -> str:
    """The SHA-256 hex digest of `data`."""
    return hashlib.sha256(data).hexdigest()


def write_json(
    path: str | os.PathLike, obj, *, indent: int | None = 1, sort_keys: bool = True
) -> None:
    """Write `obj` as JSON to `path` atomically (`atomic_path`): readers see the old file
    or the new one, never half of one. Keys are sorted unless `sort_keys=False`, so that
    equal objects give equal files; NumPy and JAX arrays and scalars are written as
    lists and numbers."""
    with atomic_path(path) as tmp:
        text = json.dumps(obj, indent=indent, sort_keys=sort_keys, default=_plain)
        tmp.write_text(text + "\n")


def _plain(x):
    if hasattr(x, "tolist") and hasattr(x, "dtype"):  # NumPy and JAX arrays, NumPy scalars
        return x.tolist()
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")
