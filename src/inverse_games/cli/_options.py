"""Command-line errors that name what to fix: a misspelt flag gets the closest real one,
a configuration file's error names the file, a bad flag value names the flag."""

from __future__ import annotations

import argparse
import dataclasses
import difflib
from collections.abc import Callable
from pathlib import Path
from typing import Any


class SuggestingParser(argparse.ArgumentParser):
    """A sub-command's parser that answers an unknown `--flag` with the closest flag of
    the command (`unrecognized argument --episods; did you mean --episodes?`), before
    any other error: a missing required flag is often the misspelt one."""

    def parse_known_args(self, args=None, namespace=None):
        if args is not None:
            self._check_flags(list(args))
        return super().parse_known_args(args, namespace)

    def _check_flags(self, args: list[str]) -> None:
        known = [s for action in self._actions for s in action.option_strings]
        for arg in args:
            if arg == "--":  # what follows is positional
                return
            if not arg.startswith("--"):
                continue
            flag = arg.split("=", 1)[0]
            # An unambiguous prefix is argparse's own abbreviation (`--epi` for --episodes).
            if any(s.startswith(flag) for s in known):
                continue
            close = difflib.get_close_matches(flag, [s for s in known if s.startswith("--")])
            hint = f"; did you mean {close[0]}?" if close else f" (see {self.prog} --help)"
            self.error(f"unrecognized argument {flag}{hint}")


def read_config(load: Callable[[Any], Any], path: str | Path | None) -> Any:
    """`load(path)`, with the file's path at the head of any error that does not name it
    (the type checks of a table name the key only)."""
    try:
        return load(path)
    except ValueError as err:
        text = str(err)
        if path is None or str(path) in text:
            raise
        raise type(err)(f"{path}: {text}") from None


def apply_flags(config: Any, table: str, flags: dict[str, tuple[str, Any]]) -> Any:
    """`config` with the fields that command-line flags set (`{field: (flag, value)}`;
    `None` values are not given), checked by the config's own checks; an error names the
    flag (`--trials: must be a positive integer, got 0`) rather than the table's key."""
    given = {field: value for field, (_, value) in flags.items() if value is not None}
    try:
        return dataclasses.replace(config, **given)
    except ValueError as err:
        text = str(err)
        for field in given:
            text = text.replace(f"[{table}] {field}", flags[field][0])
        raise type(err)(text) from None
