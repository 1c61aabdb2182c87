"""Running the documentation's ```python blocks as a user pastes them: each alone, in a
fresh Python process (`sys.executable`) in its own empty folder, two at a time, the
longest first (the blocks are compilation-bound, and XLA compiles a program on one core).

The processes share a JAX persistent compilation cache (`jax_cache`): blocks that solve
the same games load a compiled step instead of compiling it again. A cache holds compiled
programs only, so a block computes exactly what it does pasted alone; it only starts
sooner."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

TIMEOUT_S = 300  # per block; they take 10-60 s each on 2 cores
BLOCK = re.compile(r"^```python\n(.*?)^```", re.DOTALL | re.MULTILINE)


def python_blocks(text: str) -> list[str]:
    """The contents of every ```python fenced block, in order."""
    return BLOCK.findall(text)


def _run_block(code: str, folder: Path, env: dict) -> tuple[subprocess.CompletedProcess, float]:
    folder.mkdir()
    t0 = time.perf_counter()
    try:
        result = subprocess.run(
            [sys.executable, "-c", code],
            cwd=folder,
            env=env,
            capture_output=True,
            text=True,
            timeout=TIMEOUT_S,
        )
    except subprocess.TimeoutExpired as err:  # reported with the others, not raised
        text = (
            (err.stderr or b"").decode(errors="replace")
            if isinstance(err.stderr, bytes)
            else err.stderr or ""
        )
        result = subprocess.CompletedProcess(
            err.cmd, -1, "", f"timed out after {TIMEOUT_S} s\n{text}"
        )
    return result, time.perf_counter() - t0


def run_blocks(blocks: dict[str, str], folder: Path, jax_cache: Path) -> list[str]:
    """Run every block `{name: code}` alone in `folder / <n>`; the failures' reports."""
    env = {**os.environ, "MPLBACKEND": "Agg", "JAX_COMPILATION_CACHE_DIR": str(jax_cache)}
    names = list(blocks)
    order = sorted(names, key=lambda n: -len(blocks[n]))  # the longest first
    with ThreadPoolExecutor(max_workers=2) as pool:
        futures = {
            n: pool.submit(_run_block, blocks[n], folder / f"block-{names.index(n) + 1}", env)
            for n in order
        }
        outcomes = {n: futures[n].result() for n in names}
    failures = []
    for name in names:
        result, seconds = outcomes[name]
        code = blocks[name]
        print(f"{name} ({code.strip().splitlines()[0]!r}): {seconds:.1f} s")
        if result.returncode != 0:
            failures.append(
                f"{name} exited {result.returncode} after {seconds:.1f} s:\n{code}\n"
                f"--- stderr ---\n{result.stderr}\n--- stdout ---\n{result.stdout}"
            )
    return failures
