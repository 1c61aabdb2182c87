"""Progress bars that say when they are compiling.

A run's first step compiles the solver (tens of seconds); a bar that takes its rate from
that step shows an ETA hours long. `progress_bar` labels the bar "compiling" until the
first update arrives, then restarts its clock, so that the rate and the ETA count the
steps after compilation only. With the compilation cache (`inverse_games._compile_cache`)
a second run's first step loads the compiled programs and the label goes at once.
"""

from __future__ import annotations

COMPILING = "compiling, first run only"


class CompileAwareBar:
    """A tqdm bar whose clock starts at its first update (see the module)."""

    def __init__(self, total: int, desc: str, unit: str, *, initial: int = 0, **kwargs):
        from tqdm.auto import tqdm

        self.desc = desc
        self.bar = tqdm(
            total=total, initial=initial, desc=f"{desc} ({COMPILING})", unit=unit, **kwargs
        )
        self.compiled = False

    def update(self, n: int = 1) -> None:
        if not self.compiled:
            self.compiled = True
            done = self.bar.n
            self.bar.reset(total=self.bar.total)  # the clock and the rate start again
            self.bar.set_description_str(self.desc)
            self.bar.update(done)
        self.bar.update(n)

    @property
    def n(self) -> int:
        return self.bar.n

    @property
    def total(self) -> int:
        return self.bar.total

    def close(self) -> None:
        self.bar.close()


def progress_bar(
    total: int, desc: str, *, unit: str = "step", enabled: bool = True, **kwargs
) -> CompileAwareBar | None:
    """A `CompileAwareBar`, or `None` when disabled or there is nothing to do."""
    if not enabled or total == 0:
        return None
    return CompileAwareBar(total, desc, unit, **kwargs)
