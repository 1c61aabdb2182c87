"""Reading and writing a run's configuration: TOML or JSON tables `[model]` and
`[train]`, every key checked (an unknown key with the closest known one suggested, a
value of the wrong type) with a `ConfigError` naming the table and key."""

from __future__ import annotations

import dataclasses
import difflib
import json
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ._config import ConfigError, TrainConfig, VAEConfig

_TABLES = {"model": VAEConfig, "train": TrainConfig}


def coerce_value(
    where: str,
    default: Any,
    value: Any,
    *,
    items: tuple[type, str] = (object, "values"),
    nullable: bool = False,
) -> Any:
    """Convert a parsed TOML/JSON `value` to the type of the field's `default`, or raise a
    `ConfigError` starting with `where` (`"[table] key"`). A tuple field takes a list of
    `items` (their type and name); `nullable`: `None` is kept (a number otherwise). Shared
    by every configuration table (`[model]`, `[train]`, `[study]`)."""
    if nullable and value is None:
        return None
    if isinstance(default, tuple):
        kind, name = items
        if not isinstance(value, list | tuple) or not all(isinstance(v, kind) for v in value):
            raise ConfigError(f"{where}: must be a list of {name}, got {value!r}")
        return tuple(value)
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: must be true or false, got {value!r}")
        return value
    if isinstance(default, int):
        if not isinstance(value, int) or isinstance(value, bool):
            raise ConfigError(f"{where}: must be an integer, got {value!r}")
        return value
    if isinstance(default, float) or nullable:
        if not isinstance(value, int | float) or isinstance(value, bool):
            raise ConfigError(f"{where}: must be a number, got {value!r}")
        return float(value)
    if isinstance(default, str):
        if not isinstance(value, str):
            raise ConfigError(f"{where}: must be a string, got {value!r}")
        return value
    return value  # pragma: no cover - every field has one of the types above


def _coerce(table: str, field: dataclasses.Field, value: Any) -> Any:
    nullable = field.name in ("likelihood_noise", "prediction_segment", "latent_dim")
    where = f"[{table}] {field.name}"
    if field.name in ("prediction_segment", "latent_dim"):
        if value is not None and (not isinstance(value, int) or isinstance(value, bool)):
            raise ConfigError(f"{where}: must be an integer or absent, got {value!r}")
        return value
    return coerce_value(where, field.default, value, items=(int, "integers"), nullable=nullable)


def config_from_dict(data: dict, *, source: str = "config") -> tuple[VAEConfig, TrainConfig]:
    """Build both configurations from `{"model": {...}, "train": {...}}` (either table may
    be missing: defaults). `[model] preset = "authors"` starts from a named preset
    (`VAEConfig.preset`) whose fields the table's other keys override. Unknown tables or
    keys, wrong types and out-of-range values raise `ConfigError` naming them."""
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: must be a table of tables ('model', 'train')")
    unknown = sorted(set(data) - set(_TABLES))
    if unknown:
        raise ConfigError(f"{source}: unknown table(s) {unknown}; known: {sorted(_TABLES)}")
    built = []
    for table, cls in _TABLES.items():
        entries = data.get(table, {})
        if not isinstance(entries, dict):
            raise ConfigError(f"{source}: [{table}] must be a table, got {entries!r}")
        entries = dict(entries)
        preset = entries.pop("preset", None) if cls is VAEConfig else None
        cfg = build_table(cls, table, entries, source, lambda f, v, t=table: _coerce(t, f, v))
        if preset is not None:
            # A named preset, with the table's other keys overriding its fields.
            if not isinstance(preset, str):
                raise ConfigError(f"{source}: [model] preset: must be a name, got {preset!r}")
            try:
                cfg = VAEConfig.preset(preset, **{k: getattr(cfg, k) for k in entries})
            except ConfigError as err:
                raise ConfigError(f"{source}: {err}") from None
        built.append(cfg)
    return built[0], built[1]


def build_table(
    cls: type, table: str, entries: dict, source: str, coerce: Callable[[Any, Any], Any]
):
    """`cls(**entries)` for one parsed `[table]`: every key must be a field of `cls` (an
    unknown one raises `ConfigError` with the closest known key suggested), each value is
    converted by `coerce(field, value)` (which raises `ConfigError` for a wrong type), and
    a `ConfigError` of `cls`'s own checks is prefixed with `source`. Shared by every
    configuration file of the package (`[model]`, `[train]`, `[study]`)."""
    fields = {f.name: f for f in dataclasses.fields(cls)}
    kwargs = {}
    for key, value in entries.items():
        if key not in fields:
            close = difflib.get_close_matches(key, list(fields), n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise ConfigError(
                f"{source}: [{table}] unknown key {key!r}{hint} (known: {sorted(fields)})"
            )
        kwargs[key] = coerce(fields[key], value)
    try:
        return cls(**kwargs)
    except ConfigError as err:
        raise ConfigError(f"{source}: {err}") from None


def load_config(path: str | Path) -> tuple[VAEConfig, TrainConfig]:
    """Read a `.toml` or `.json` configuration file (see `config_from_dict`)."""
    return config_from_dict(read_config_file(path), source=str(path))


def read_config_file(path: str | Path) -> dict:
    """The parsed contents of a `.toml` or `.json` configuration file; `ConfigError`
    naming the file when it is missing, of another type, or not valid."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: no such configuration file")
    text = path.read_text()
    try:
        if path.suffix == ".json":
            data = json.loads(text)
        elif path.suffix == ".toml":
            data = tomllib.loads(text)
        else:
            raise ConfigError(f"{path}: configuration files are .toml or .json")
    except (json.JSONDecodeError, tomllib.TOMLDecodeError) as err:
        raise ConfigError(f"{path}: not valid {path.suffix[1:].upper()} ({err})") from None
    return data


def config_to_dict(model: VAEConfig, train: TrainConfig) -> dict:
    """The inverse of `config_from_dict` (JSON-serialisable)."""

    def table(cfg):
        out = {}
        for f in dataclasses.fields(cfg):
            v = getattr(cfg, f.name)
            out[f.name] = list(v) if isinstance(v, tuple) else v
        return out

    return {"model": table(model), "train": table(train)}
