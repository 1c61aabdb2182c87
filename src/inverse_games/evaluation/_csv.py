"""Trial tables as CSV files (stdlib `csv`, no pickle): exact, atomic, checked on read.

Format: a header row `TRIAL_COLUMNS`, then one row per (trial, planner). Floats are
written with `repr`, which round-trips exactly (`float(repr(x)) == x`, `nan` and
`inf` included); integers in decimal; `collision` as `0` / `1`. Writing goes through a
temporary file renamed onto the target (`inverse_games._io.atomic_path`), so a reader
never sees half a table.
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from .._io import atomic_path
from ._table import COLUMN_TYPES, TRIAL_COLUMNS


def _format(value: object, kind: type, column: str, index: int) -> str:
    if kind is bool:
        if not isinstance(value, bool | int | np.bool_ | np.integer) or value not in (0, 1):
            raise ValueError(
                f"write_trials_csv: row {index}: {column} must be a bool, got {value!r}"
            )
        return "1" if value else "0"
    if kind is int:
        try:
            whole = not isinstance(value, bool) and int(value) == value
        except (TypeError, ValueError, OverflowError):  # e.g. a string, NaN, inf
            whole = False
        if not whole:
            raise ValueError(
                f"write_trials_csv: row {index}: {column} must be an integer, got {value!r}"
            )
        return str(int(value))
    if kind is float:
        return repr(float(value))
    return str(value)


def write_trials_csv(path: str | os.PathLike, rows: Sequence[Mapping[str, object]]) -> Path:
    """Write a trial table (rows with exactly the columns `TRIAL_COLUMNS`) to `path`
    atomically; returns the path."""
    lines = []
    for i, row in enumerate(rows):
        keys, want = set(row), set(TRIAL_COLUMNS)
        if keys != want:
            raise ValueError(
                f"write_trials_csv: row {i} lacks the columns {sorted(want - keys)} "
                f"and has the unknown columns {sorted(keys - want)}"
            )
        lines.append([_format(row[c], COLUMN_TYPES[c], c, i) for c in TRIAL_COLUMNS])
    path = Path(path)
    with atomic_path(path) as tmp:
        with open(tmp, "w", newline="", encoding="utf-8") as f:
            writer = csv.writer(f, lineterminator="\n")
            writer.writerow(TRIAL_COLUMNS)
            writer.writerows(lines)
    return path


def _parse(text: str, kind: type) -> object:
    if kind is bool:
        if text not in ("0", "1"):
            raise ValueError(f"{text!r} is not 0 or 1")
        return text == "1"
    if kind is int:
        return int(text)
    if kind is float:
        value = float(text)
        # float() also takes words such as "infinity"; only what repr writes is valid.
        bad_nan = math.isnan(value) and text != "nan"
        if bad_nan or (math.isinf(value) and text not in ("inf", "-inf")):
            raise ValueError(f"{text!r} is not a number as written by repr")
        return value
    return text


def read_trials_csv(path: str | os.PathLike) -> list[dict[str, object]]:
    """Read a trial table written by `write_trials_csv`: rows as dicts with typed values
    (`COLUMN_TYPES`).

    Raises:
        ValueError: naming the file and line for a wrong or missing header, a row with
            the wrong number of fields, or a value that does not parse as its column's
            type (e.g. a non-numeric `min_distance`).
    """
    path = Path(path)
    rows = []
    with open(path, newline="", encoding="utf-8") as f:
        reader = csv.reader(f)
        header = next(reader, None)
        if header is None:
            raise ValueError(f"{path}: empty file, expected the header {list(TRIAL_COLUMNS)}")
        if tuple(header) != TRIAL_COLUMNS:
            raise ValueError(
                f"{path}:{reader.line_num}: wrong header {header}, expected {list(TRIAL_COLUMNS)}"
            )
        for fields in reader:
            where = f"{path}:{reader.line_num}"
            if len(fields) != len(TRIAL_COLUMNS):
                raise ValueError(f"{where}: {len(fields)} fields, expected {len(TRIAL_COLUMNS)}")
            row = {}
            for column, text in zip(TRIAL_COLUMNS, fields, strict=True):
                kind = COLUMN_TYPES[column]
                try:
                    row[column] = _parse(text, kind)
                except ValueError:
                    raise ValueError(
                        f"{where}: column {column!r}: {text!r} is not a valid {kind.__name__}"
                    ) from None
            rows.append(row)
    return rows
