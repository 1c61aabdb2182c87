"""Reading a PyTorch weights file without PyTorch and without running its pickle's code.

A `.pth` state dict is a pickle. Unpickling an arbitrary file can run arbitrary code, so
this reader (like `torch.load(weights_only=True)`) lets the pickle name only the four
things a state dict of float and integer tensors needs (an `OrderedDict`, the tensor
rebuild function and two storage types), maps each to a local stand-in, and refuses
everything else; tensors become numpy arrays. The file is also checked against a known
SHA-256 before it is parsed when the caller gives one (`read_state_dict`), so a weights
file that is not the expected one is never read at all.

Both of PyTorch's layouts are read: the legacy one (a sequence of pickles followed by the
raw storages; the EfficientNet-Lite0 file on PyPI is of this kind) and the zip one
(`archive/data.pkl` with storages as `archive/data/<key>`).
"""

from __future__ import annotations

import collections
import hashlib
import io
import pickle
import struct
import zipfile
from pathlib import Path

import numpy as np

LEGACY_MAGIC = 0x1950A86A20F9469CFC6C
_DTYPES = {
    "FloatStorage": np.float32,
    "DoubleStorage": np.float64,
    "HalfStorage": np.float16,
    "LongStorage": np.int64,
    "IntStorage": np.int32,
}


class WeightsError(ValueError):
    """A weights file is missing, not the expected one, or not a plain state dict."""


class _Storage:
    def __init__(self, key: str, dtype, numel: int):
        self.key, self.dtype, self.numel = key, dtype, numel
        self.data: np.ndarray | None = None


class _Tensor:
    def __init__(self, storage: _Storage, offset: int, size, stride):
        self.storage, self.offset, self.size, self.stride = storage, offset, size, stride

    def array(self) -> np.ndarray:
        data = self.storage.data
        if data is None:
            raise WeightsError(f"weights file: a tensor's storage {self.storage.key!r} has no data")
        size, stride, offset = tuple(self.size), tuple(self.stride), self.offset
        ints = all(isinstance(v, int) and not isinstance(v, bool) for v in (*size, *stride, offset))
        if not ints or len(size) != len(stride) or offset < 0 or min((*size, *stride, 0)) < 0:
            raise WeightsError(
                f"weights file: a tensor of size {size}, stride {stride}, offset {offset!r} "
                "is not a plain view of its storage"
            )
        # The last element a view reaches must lie inside the storage: as_strided itself
        # would read whatever memory follows the buffer.
        last = offset + sum((n - 1) * k for n, k in zip(size, stride, strict=True))
        if all(size) and last >= len(data):
            raise WeightsError(
                f"weights file: a tensor of size {size} at offset {offset} runs past its "
                f"storage of {len(data)} elements"
            )
        itemsize = data.dtype.itemsize
        view = np.lib.stride_tricks.as_strided(
            data[self.offset :],
            shape=tuple(self.size),
            strides=tuple(s * itemsize for s in self.stride),
            writeable=False,
        )
        return np.array(view)  # a copy: the file's buffer is released


def _rebuild_tensor_v2(storage, storage_offset, size, stride, *_):
    if not isinstance(storage, _Storage):
        raise WeightsError("weights file: a tensor without a storage")
    return _Tensor(storage, storage_offset, size, stride)


class _StorageType:
    def __init__(self, name: str):
        self.dtype = _DTYPES[name]


class _Restricted(pickle.Unpickler):
    """An unpickler that resolves only the names a plain state dict uses."""

    def __init__(self, file, storages: dict[str, _Storage]):
        super().__init__(file)
        self.storages = storages

    def find_class(self, module, name):
        if (module, name) == ("collections", "OrderedDict"):
            return collections.OrderedDict
        if (module, name) == ("torch._utils", "_rebuild_tensor_v2"):
            return _rebuild_tensor_v2
        if module == "torch" and name in _DTYPES:
            return _StorageType(name)
        raise WeightsError(
            f"weights file: refuses to load {module}.{name} (not a plain state dict)"
        )

    def persistent_load(self, pid):
        if not (isinstance(pid, tuple) and pid and pid[0] == "storage"):
            raise WeightsError(f"weights file: unexpected persistent id {pid!r:.60}")
        storage_type, key, numel = pid[1], str(pid[2]), pid[4]
        if not isinstance(storage_type, _StorageType):
            raise WeightsError("weights file: a storage of an unknown type")
        if key not in self.storages:
            self.storages[key] = _Storage(key, storage_type.dtype, int(numel))
        return self.storages[key]


def _resolve(obj) -> dict[str, np.ndarray]:
    if not isinstance(obj, dict):
        raise WeightsError(f"weights file: holds a {type(obj).__name__}, not a state dict")
    out = {}
    for name, value in obj.items():
        if isinstance(value, _Tensor):
            out[str(name)] = value.array()
        elif isinstance(value, dict):
            raise WeightsError(
                f"weights file: entry {name!r} is a nested dict (a checkpoint?); save its "
                "state dict alone, or read it and pick the tensors yourself"
            )
    if not out:
        raise WeightsError("weights file: holds no tensors")
    return out


def _read_legacy(raw: bytes) -> dict[str, np.ndarray]:
    f = io.BytesIO(raw)
    header = _Restricted(f, {})
    if header.load() != LEGACY_MAGIC:
        raise WeightsError("weights file: not a PyTorch file (wrong magic number)")
    header.load()  # protocol version
    header.load()  # sizes of the machine that wrote it
    storages: dict[str, _Storage] = {}
    state = _Restricted(f, storages).load()
    keys = _Restricted(f, {}).load()
    for key in keys:
        storage = storages[str(key)]
        (numel,) = struct.unpack("<q", f.read(8))
        if numel < 0 or numel != storage.numel:
            raise WeightsError(f"weights file: storage {storage.key!r} has a bad size {numel}")
        nbytes = numel * np.dtype(storage.dtype).itemsize
        buffer = f.read(nbytes)
        if len(buffer) != nbytes:
            raise WeightsError("weights file: truncated (a storage ends early)")
        storage.data = np.frombuffer(buffer, storage.dtype)
    return _resolve(state)


def _read_zip(raw: bytes) -> dict[str, np.ndarray]:
    with zipfile.ZipFile(io.BytesIO(raw)) as z:
        names = z.namelist()
        pkl = next((n for n in names if n.endswith("/data.pkl") or n == "data.pkl"), None)
        if pkl is None:
            raise WeightsError("weights file: a zip without data.pkl")
        prefix = pkl[: -len("data.pkl")]
        storages: dict[str, _Storage] = {}
        state = _Restricted(io.BytesIO(z.read(pkl)), storages).load()
        for key, storage in storages.items():
            storage.data = np.frombuffer(z.read(f"{prefix}data/{key}"), storage.dtype)
    return _resolve(state)


def read_state_dict(path: str | Path, *, sha256: str | None = None) -> dict[str, np.ndarray]:
    """The tensors of a PyTorch state dict file as numpy arrays, by name (see the module
    docstring); `sha256` checks the file before it is parsed."""
    path = Path(path)
    if not path.is_file():
        raise WeightsError(f"{path}: no such weights file")
    raw = path.read_bytes()
    if sha256 is not None and hashlib.sha256(raw).hexdigest() != sha256:
        raise WeightsError(f"{path}: not the expected weights file (SHA-256 differs)")
    try:
        return _read_zip(raw) if zipfile.is_zipfile(io.BytesIO(raw)) else _read_legacy(raw)
    except WeightsError:
        raise
    except (
        pickle.UnpicklingError, EOFError, KeyError, IndexError, struct.error, TypeError,
        ValueError, AttributeError, zipfile.BadZipFile,
    ) as err:  # fmt: skip
        raise WeightsError(f"{path}: unreadable weights file ({err})") from None
