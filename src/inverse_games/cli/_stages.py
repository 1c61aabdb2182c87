"""Stage lines of long commands (the demo): every stage says what it does before it
starts, and, when its first seconds go to compilation, that they do.

Why: a stage that compiles the game solver is silent for tens of seconds on a first run
(no bar can move before the first step), and a progress bar's first rate includes that
compilation. A line printed (and flushed, so that it shows at once through a pipe)
before the stage tells the user what the wait is.
"""

from __future__ import annotations

import sys
from typing import TextIO

# What a failed solve is, for the lines that count them (the dataset's and the bars').
FAILED_SOLVES = (
    "a failed solve is a step where the game solver stopped short of its tolerance; the "
    "car then follows the rest of its previous plan (braking once it runs out), as a "
    "real planner would, and training leaves out the windows that contain one"
)


def announce(
    text: str,
    *,
    compiling: str | None = None,
    seconds: float | None = None,
    stream: TextIO | None = None,
) -> str:
    """Print `  text ...` at once (flushed); a stage that starts by compiling says what
    (`compiling`) and about how long that takes on a first run (`seconds`, measured on 2
    cores: later runs load the compiled programs from the cache). Returns the line."""
    note = ""
    if compiling is not None:
        note = f" (compiling {compiling} first" + (
            f": about {seconds:.0f} s on 2 cores on a first run)" if seconds else ")"
        )
    line = f"  {text}{note} ..."
    out = sys.stdout if stream is None else stream
    print(line, file=out, flush=True)
    return line
