"""The README's own `Line` scenario ("Define your own game"), taken from the README's
text rather than copied, so the tests that use it (the study, the figures, `show` and
`evaluate`) test the scenario a user reads. The block's definitions (everything before
its first `generate_dataset(` call) run once per process: `@register_scenario` registers
the name `"line"`, and a second class of that name would be refused."""

from __future__ import annotations

import functools
import sys
import types
from pathlib import Path

from _doc_blocks import python_blocks

README = Path(__file__).resolve().parents[1] / "README.md"


@functools.cache
def readme_line() -> type:
    """The README's `Line` class (registered under `"line"`)."""
    block = next(b for b in python_blocks(README.read_text("utf-8")) if "class Line(" in b)
    definitions = block[: block.index("\ngenerate_dataset(")]
    # A module of its own: dataclasses (and pickling) look classes up by their module.
    module = types.ModuleType("readme_line_scenario")
    sys.modules[module.__name__] = module
    exec(compile(definitions, f"{README}:Line", "exec"), module.__dict__)
    return module.Line
