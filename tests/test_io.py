"""The file helpers: SHA-256 digests against hashlib, and atomic JSON that leaves the old
file in place when writing fails."""

import hashlib
import json

import pytest

from inverse_games._io import sha256_bytes, sha256_file, write_json


def test_digests_match_hashlib(tmp_path):
    data = bytes(range(256)) * 9000  # more than one 1 MiB block
    path = tmp_path / "blob.bin"
    path.write_bytes(data)
    assert sha256_file(path) == hashlib.sha256(data).hexdigest() == sha256_bytes(data)


def test_write_json_is_atomic_and_sorted(tmp_path):
    path = tmp_path / "a.json"
    write_json(path, {"b": 1, "a": [1, 2]})
    assert json.loads(path.read_text()) == {"a": [1, 2], "b": 1}
    assert path.read_text().index('"a"') < path.read_text().index('"b"')
    with pytest.raises(TypeError):
        write_json(path, {"bad": object()})  # not serialisable: the old file stays
    assert json.loads(path.read_text()) == {"a": [1, 2], "b": 1}
    assert [p.name for p in tmp_path.iterdir()] == ["a.json"]  # no temporary left
