"""README.md runs as written: every ```python block, pasted alone into an empty folder,
exits 0; the README stays a short guide (at most 300 lines); and its Quickstart test
command is the one `.ci/run` runs.

Each block runs in a fresh Python process (`sys.executable`) in its own empty temporary
folder, two at a time, the longest first (the blocks are compilation-bound, and XLA
compiles a program on one core). The processes share a JAX persistent compilation cache
in the test's temporary folder: the generating, posterior and evaluation blocks simulate
the same intersection episodes, so those that start later load the solver's compiled
step instead of compiling it again. A cache holds compiled programs only, so a block
computes exactly what it does pasted alone; it only starts sooner.
"""

import os
import re
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
MAX_LINES = 300
TIMEOUT_S = 300  # per block; they take 10-60 s each on 2 cores
BLOCK = re.compile(r"^```python\n(.*?)^```", re.DOTALL | re.MULTILINE)


def python_blocks(text: str) -> list[str]:
    """The contents of every ```python fenced block, in order."""
    return BLOCK.findall(text)


def _run_block(code: str, folder: Path, env: dict) -> tuple[subprocess.CompletedProcess, float]:
    folder.mkdir()
    t0 = time.perf_counter()
    result = subprocess.run(
        [sys.executable, "-c", code],
        cwd=folder,
        env=env,
        capture_output=True,
        text=True,
        timeout=TIMEOUT_S,
    )
    return result, time.perf_counter() - t0


def test_readme_is_at_most_300_lines():
    n = len(README.read_text(encoding="utf-8").splitlines())
    assert n <= MAX_LINES, f"README.md has {n} lines, more than {MAX_LINES}"


def test_the_quickstart_test_command_is_what_ci_runs():
    """The Quickstart's two commands: the demo, then the test command, which `.ci/run`
    runs verbatim as its last line (so that its exit status is CI's)."""
    text = README.read_text(encoding="utf-8")
    quickstart = text[text.index("## Quickstart") :]
    block = re.search(r"^```bash\n(.*?)^```", quickstart, re.DOTALL | re.MULTILINE)
    demo, test = block.group(1).strip().splitlines()
    assert demo == "pip install . && inverse-games demo"
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8").strip().splitlines()
    assert ci[-1] == test


def test_block_extraction_finds_python_fences_only():
    text = "```bash\nls\n```\n```python\nprint(1)\n```\ntext\n```python\nx = 2\n```\n"
    assert python_blocks(text) == ["print(1)\n", "x = 2\n"]


def test_every_readme_python_block_runs_alone_in_an_empty_folder(tmp_path):
    blocks = python_blocks(README.read_text(encoding="utf-8"))
    assert blocks, "README.md has no ```python block"
    env = {
        **os.environ,
        "MPLBACKEND": "Agg",
        "JAX_COMPILATION_CACHE_DIR": str(tmp_path / "jax-cache"),
    }
    # The longest block (the training) first: the others then share the second worker.
    order = sorted(range(len(blocks)), key=lambda i: -len(blocks[i]))
    with ThreadPoolExecutor(max_workers=2) as pool:
        futures = {
            i: pool.submit(_run_block, blocks[i], tmp_path / f"block-{i + 1}", env) for i in order
        }
        outcomes = [futures[i].result() for i in range(len(blocks))]
    failures = []
    for i, (code, (result, seconds)) in enumerate(zip(blocks, outcomes, strict=True), 1):
        first = code.strip().splitlines()[0]
        print(f"README python block {i} ({first!r}): {seconds:.1f} s")
        if result.returncode != 0:
            failures.append(
                f"README python block {i} exited {result.returncode} after {seconds:.1f} s:\n"
                f"{code}\n--- stderr ---\n{result.stderr}\n--- stdout ---\n{result.stdout}"
            )
    assert not failures, "\n\n".join(failures)
