"""Multi-host JAX: two local processes joined by `jax.distributed` (tests/_distributed.py)
see both devices and compute a sum over data split between them."""

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

HERE = Path(__file__).parent


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_two_processes_share_a_sum():
    port = _free_port()
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "JAX_PLATFORMS")}
    env["JAX_PLATFORMS"] = "cpu"
    procs = [
        subprocess.Popen(
            [sys.executable, str(HERE / "_distributed.py"), str(port), str(i)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
        )  # fmt: skip
        for i in range(2)
    ]
    outs = []
    for p in procs:
        try:
            out, err = p.communicate(timeout=180)
        except subprocess.TimeoutExpired:
            for q in procs:
                q.kill()
            pytest.fail("jax.distributed processes did not finish in 180 s")
        if p.returncode != 0 and "gloo" in err.lower() and "not" in err.lower():
            pytest.skip(f"this jaxlib has no gloo CPU collectives: {err.strip()[-300:]}")
        assert p.returncode == 0, err[-3000:]
        outs.append(json.loads(out.strip().splitlines()[-1]))
    assert sorted(o["process"] for o in outs) == [0, 1]
    expected = 3.0 * sum(i * i for i in range(8))  # rows 0..7, three columns each
    for o in outs:
        assert o["processes"] == 2 and o["global_devices"] == 2 and o["local_devices"] == 1
        assert o["total"] == expected
