"""README.md runs as written: every ```python block, pasted alone into an empty folder,
exits 0 (tests/_doc_blocks.py); the README stays a short guide (at most 300 lines); and
its Quickstart test command is the one `.ci/run` runs.
"""

import re
from pathlib import Path

from _doc_blocks import python_blocks, run_blocks

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
MAX_LINES = 300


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
    assert demo == 'pip install ".[vision]" && inverse-games demo'
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8").strip().splitlines()
    assert ci[-1] == test


def test_block_extraction_finds_python_fences_only():
    text = "```bash\nls\n```\n```python\nprint(1)\n```\ntext\n```python\nx = 2\n```\n"
    assert python_blocks(text) == ["print(1)\n", "x = 2\n"]


def test_every_readme_python_block_runs_alone_in_an_empty_folder(tmp_path, docs_jax_cache):
    blocks = python_blocks(README.read_text(encoding="utf-8"))
    assert blocks, "README.md has no ```python block"
    named = {f"README python block {i}": code for i, code in enumerate(blocks, 1)}
    failures = run_blocks(named, tmp_path, docs_jax_cache)
    assert not failures, "\n\n".join(failures)
