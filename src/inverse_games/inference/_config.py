"""Configuration of a structured VAE and of its training, validated on construction.

A run's configuration is two tables, `[model]` (`VAEConfig`) and `[train]`
(`TrainConfig`), in a TOML or JSON file (`load_config`). Every key is checked: an unknown
key (with the closest known one suggested), a value of the wrong type and an
out-of-range value each raise a `ConfigError` naming the table and key.
"""

from __future__ import annotations

import dataclasses
import difflib
import json
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import equinox as eqx


class ConfigError(ValueError):
    """An invalid configuration file or value."""


class VAEConfig(eqx.Module):
    """Sizes and likelihood of a structured VAE (defaults: the authors' intersection model,
    ../shared/reference/experiment_settings.md).

    Attributes:
        latent_dim: dimension of the latent `z` (16).
        encoder_widths: hidden widths of the encoder MLP (ReLU), `(128, 128)`; its output
            layer gives the mean and the standard deviation (softplus + `min_scale`) of
            `q(z | y)`.
        decoder_widths: hidden widths of the decoder MLP (ReLU), `(80, 80)`; its output is
            tanh-squashed into the scenario's `hidden_box`.
        min_scale: floor added to the encoder's standard deviation.
        likelihood_variance: variance of the Gaussian likelihood per observation
            dimension, in units of that dimension's variance over the training windows.
            The authors' loss (sum of squared z-normalised errors) is `0.5`: a broad
            likelihood, the spread of the whole dataset.
        likelihood_noise: if set, the likelihood's standard deviation in the
            observation's own units (for example the dataset's observation noise); it
            replaces `likelihood_variance` (variance `noise^2 / std_train^2` in normalised
            units).
    """

    latent_dim: int = 16
    encoder_widths: tuple[int, ...] = (128, 128)
    decoder_widths: tuple[int, ...] = (80, 80)
    min_scale: float = 1e-6
    likelihood_variance: float = 0.5
    likelihood_noise: float | None = None

    def __check_init__(self):
        _positive_int("model", "latent_dim", self.latent_dim)
        for name in ("encoder_widths", "decoder_widths"):
            widths = getattr(self, name)
            if not isinstance(widths, tuple) or not widths:
                raise ConfigError(f"[model] {name}: must be a non-empty list of widths")
            for w in widths:
                _positive_int("model", name, w)
        _positive("model", "min_scale", self.min_scale)
        _positive("model", "likelihood_variance", self.likelihood_variance)
        if self.likelihood_noise is not None:
            _positive("model", "likelihood_noise", self.likelihood_noise)


class TrainConfig(eqx.Module):
    """How a structured VAE is trained (`train`).

    Attributes:
        epochs: passes over the training windows (24: on the 700-episode intersection
            dataset the validation loss reaches its plateau at epoch 18 with the default
            schedule, about 50 minutes on 2 cores; bench/vae.py).
        batch_size: windows per step (128, the authors'); the last incomplete batch of an
            epoch is left out (each epoch shuffles anew, so every window is used).
        learning_rate: Adam's step size. The authors used 2e-4 (constant) for 1000
            epochs; our default 1e-3 with a cosine decay to `final_lr_fraction` reaches
            a validation plateau in 18 epochs (bench/vae.py; the authors' setting was not
            run here). Before the decay settles it, the validation loss moves by up to
            15% between epochs at this rate.
        schedule: `"cosine"` (decay over `epochs`) or `"constant"`.
        final_lr_fraction: learning rate at the end of a cosine schedule, as a fraction.
        clip_value: gradients are clipped element-wise to `[-clip_value, clip_value]` (50,
            the authors').
        kl_weight: weight of the KL term (1 for the ELBO).
        seed: seeds initialisation, shuffling and the reparameterisation noise.
        warm_start: keep each window's last equilibrium and start its next solve there.
        skip_failed_windows: leave out windows with a failed simulation step.
        val_windows: validation windows evaluated each epoch, with fixed noise so that
            epochs compare; `0` (default) means all, a positive number a fixed random
            subset. All: a subset of 2048 intersection windows made the validation loss
            wander by about 2% from epoch to epoch, too much to see a plateau.
        solver_max_iterations: Newton iterations per training solve.
        keep_models: also keep every epoch's model (`models/model-EEEEE.eqx`, loadable
            with `load_run(folder, epoch=E)`), e.g. to evaluate the model where the
            validation loss reached its plateau.
    """

    epochs: int = 24
    batch_size: int = 128
    learning_rate: float = 1e-3
    schedule: str = "cosine"
    final_lr_fraction: float = 0.05
    clip_value: float = 50.0
    kl_weight: float = 1.0
    seed: int = 0
    warm_start: bool = True
    skip_failed_windows: bool = True
    val_windows: int = 0
    solver_max_iterations: int = 100
    keep_models: bool = False

    def __check_init__(self):
        for name in ("epochs", "batch_size", "solver_max_iterations"):
            _positive_int("train", name, getattr(self, name))
        _positive("train", "learning_rate", self.learning_rate)
        _positive("train", "clip_value", self.clip_value)
        if not isinstance(self.kl_weight, int | float) or self.kl_weight < 0:
            raise ConfigError(f"[train] kl_weight: must be >= 0, got {self.kl_weight!r}")
        if self.schedule not in ("cosine", "constant"):
            raise ConfigError(
                f"[train] schedule: must be 'cosine' or 'constant', got {self.schedule!r}"
            )
        if not 0 < self.final_lr_fraction <= 1:
            raise ConfigError(
                f"[train] final_lr_fraction: must be in (0, 1], got {self.final_lr_fraction}"
            )
        if not isinstance(self.val_windows, int) or self.val_windows < 0:
            raise ConfigError(
                f"[train] val_windows: must be an integer >= 0, got {self.val_windows!r}"
            )
        if not isinstance(self.seed, int) or isinstance(self.seed, bool):
            raise ConfigError(f"[train] seed: must be an integer, got {self.seed!r}")


def _positive_int(table: str, name: str, value) -> None:
    if not isinstance(value, int) or isinstance(value, bool) or value < 1:
        raise ConfigError(f"[{table}] {name}: must be a positive integer, got {value!r}")


def _positive(table: str, name: str, value) -> None:
    if not isinstance(value, int | float) or isinstance(value, bool) or not value > 0:
        raise ConfigError(f"[{table}] {name}: must be a positive number, got {value!r}")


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
    nullable = field.default is None and field.name == "likelihood_noise"
    where = f"[{table}] {field.name}"
    return coerce_value(where, field.default, value, items=(int, "integers"), nullable=nullable)


def config_from_dict(data: dict, *, source: str = "config") -> tuple[VAEConfig, TrainConfig]:
    """Build both configurations from `{"model": {...}, "train": {...}}` (either table may
    be missing: defaults). Unknown tables or keys, wrong types and out-of-range values
    raise `ConfigError` naming them."""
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
        built.append(
            build_table(cls, table, entries, source, lambda f, v, t=table: _coerce(t, f, v))
        )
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
