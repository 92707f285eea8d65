"""Frozen configuration dataclasses and TOML loading; unknown keys raise :class:`ConfigError`."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import tomllib
import typing
from pathlib import Path
from typing import Any, Mapping, TypeVar

from foreco.errors import ConfigError

C = TypeVar("C")


def config_from_mapping(cls: type[C], values: Mapping[str, Any], where: str = "config") -> C:
    """Build dataclass ``cls`` from ``values``; lists become tuples, unknown keys are errors."""
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"{cls!r} is not a dataclass")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - set(fields))
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {unknown}; valid keys are {sorted(fields)}")
    kwargs: dict[str, Any] = {}
    for key, value in values.items():
        hint = hints.get(key)
        if dataclasses.is_dataclass(hint) and isinstance(value, Mapping):
            kwargs[key] = config_from_mapping(hint, value, f"{where}.{key}")
        elif isinstance(value, list):
            kwargs[key] = tuple(value)
        else:
            _check_scalar(hint, value, f"{where}: '{key}'")
            kwargs[key] = value
    try:
        return cls(**kwargs)
    except TypeError as exc:
        raise ConfigError(f"{where}: {exc}") from exc


def _numeric_kinds(hint: Any) -> set[type]:
    """``{int}``, ``{float}``, ``{int, float}`` or empty: the numbers a type hint allows."""
    args = typing.get_args(hint) or (hint,)
    return {a for a in args if a in (int, float)}


def _check_scalar(hint: Any, value: Any, where: str) -> None:
    """Booleans are not numbers; NaN and infinity are no setting (no file setting means
    "forever": a duration or a deadline of inf would only fail later, after work)."""
    kinds = _numeric_kinds(hint)
    if not kinds or bool in (typing.get_args(hint) or (hint,)):
        return
    if isinstance(value, bool):
        raise ConfigError(f"{where} must be a number, got {value!r}")
    if isinstance(value, float) and not math.isfinite(value):
        raise ConfigError(f"{where} must be a finite number, got {value!r}")


def config_with(base: C, values: Mapping[str, Any], where: str = "config") -> C:
    """``base`` with ``values`` applied on top (nested tables field by field): a preset first,
    then a file's values. Unknown keys and bad scalars raise ConfigError, as in
    :func:`config_from_mapping`."""
    fields = {f.name for f in dataclasses.fields(base)}
    unknown = sorted(set(values) - fields)
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {unknown}; valid keys are {sorted(fields)}")
    hints = typing.get_type_hints(type(base))
    changes: dict[str, Any] = {}
    for key, value in values.items():
        current = getattr(base, key)
        if dataclasses.is_dataclass(current) and isinstance(value, Mapping):
            changes[key] = config_with(current, value, f"{where}.{key}")
        elif isinstance(value, list):
            changes[key] = tuple(value)
        else:
            _check_scalar(hints.get(key), value, f"{where}: '{key}'")
            changes[key] = value
    try:
        return dataclasses.replace(base, **changes)
    except TypeError as exc:
        raise ConfigError(f"{where}: {exc}") from exc


def load_toml_config(cls: type[C], path: str | Path, section: str | None = None,
                     overrides: dict[str, Any] | None = None, base: Any = None) -> C:
    """Read ``cls`` from a TOML file (optionally from one ``[section]``); ``overrides`` (for
    example command-line flags) replace the file's top-level values. With ``base`` (a preset
    such as ``--quick``'s) the file's values are applied on top of it (:func:`config_with`)."""
    source = Path(path)
    try:
        data = tomllib.loads(source.read_text(encoding="utf-8-sig"))   # a BOM is skipped
    except FileNotFoundError:
        raise ConfigError(f"config file {str(source)!r} does not exist") from None
    except IsADirectoryError:
        raise ConfigError(f"config file {str(source)!r} is a folder, not a TOML file") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"config file {str(source)!r} is not UTF-8 text (byte "
                          f"{exc.start}): not a TOML file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config file {str(source)!r} is not valid TOML: {exc}") from exc
    if section is not None:
        if section not in data:
            raise ConfigError(f"config file {str(source)!r} has no [{section}] section")
        data = data[section]
    if overrides:
        data = {**data, **overrides}
    if base is not None:
        return config_with(base, data, where=str(source))
    return config_from_mapping(cls, data, where=str(source))


def config_to_dict(config: Any) -> Any:
    """Plain-dict form of a config dataclass (tuples become lists), for reports and hashing."""
    plain = dataclasses.asdict(config) if dataclasses.is_dataclass(config) else config
    return json.loads(json.dumps(plain, default=list))


def config_hash(config: Any) -> str:
    """Short stable hash of a config, to name caches and tag results."""
    blob = json.dumps(config_to_dict(config), sort_keys=True).encode()
    return hashlib.sha256(blob).hexdigest()[:12]
