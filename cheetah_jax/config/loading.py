"""The config engine: TOML files -> frozen dataclasses, validated with one clear line per error.

:func:`load_section` turns a mapping into a dataclass, rejecting unknown keys, wrong types and values the
dataclass's ``validate`` finds impossible, always naming the offending key. ``--set section.key=value``
overrides (:func:`apply_overrides`) are applied to the raw mapping before validation, so they get the same
checks. This module imports nothing of the project: every other layer may build on it.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import types
import typing
from pathlib import Path
from typing import Any, Literal, Mapping


class ConfigError(ValueError):
    """A config problem, stated in one line that names the key and says how to fix it."""


def load_toml(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"config file '{path}' does not exist: pass a path to a TOML file (see configs/)")
    try:
        return tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config file '{path}' is not valid TOML: {exc}") from None
    except UnicodeDecodeError:
        raise ConfigError(f"config file '{path}' is not text: pass a TOML file (see configs/)") from None


def load_flat_config(path: str | Path, keys: Mapping[str, type]) -> dict[str, Any]:
    """A benchmark's flat TOML config: exactly ``keys``, each of its type (an integer is accepted as a float)."""
    data = load_toml(path)
    unknown, missing = sorted(set(data) - set(keys)), sorted(set(keys) - set(data))
    if unknown:
        raise ConfigError(f"{path}: unknown key '{unknown[0]}', known keys are {sorted(keys)}")
    if missing:
        raise ConfigError(f"{path}: missing key '{missing[0]}'")
    for key, kind in keys.items():
        if kind is float and isinstance(data[key], int) and not isinstance(data[key], bool):
            data[key] = float(data[key])
        if not isinstance(data[key], kind):
            raise ConfigError(f"{path}: '{key}' must be a {kind.__name__}")
    return data


def apply_overrides(data: Mapping[str, Any], overrides: typing.Iterable[str]) -> dict[str, Any]:
    """Apply ``section.key=value`` overrides (values parsed as TOML, else taken as strings) to a nested mapping."""
    result = _deep_copy(data)
    for item in overrides:
        key, sep, raw = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"--set '{item}' is not of the form section.key=value")
        try:
            value = tomllib.loads(f"v = {raw}")["v"]
        except tomllib.TOMLDecodeError:
            value = raw
        *parents, leaf = key.strip().split(".")
        node = result
        for part in parents:
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                raise ConfigError(f"--set '{item}': '{part}' is a value, not a section")
            node = child
        node[leaf] = value
    return result


def load_section(cls: type, data: Any, where: str) -> Any:
    """Build the dataclass ``cls`` from a mapping, checking keys and types; ``where`` names it in errors."""
    if isinstance(data, cls):
        return data
    if not isinstance(data, Mapping):
        raise ConfigError(f"[{where}] must be a table of keys, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(f"unknown key '{_join(where, unknown[0])}': known keys of [{where}] are {sorted(fields)}")
    values = {name: _coerce(hints[name], data[name], _join(where, name)) for name in fields if name in data}
    obj = cls(**values)
    if hasattr(obj, "validate"):
        obj.validate()
    return obj


def config_to_dict(cfg: Any) -> dict[str, Any]:
    """A plain nested dict (tuples as lists, ``None`` values dropped) that TOML and JSON can hold."""
    out: dict[str, Any] = {}
    for field in dataclasses.fields(cfg):
        value = getattr(cfg, field.name)
        if value is None:
            continue
        if dataclasses.is_dataclass(value):
            value = config_to_dict(value)
        elif isinstance(value, tuple):
            value = [config_to_dict(v) if dataclasses.is_dataclass(v) else v for v in value]
        out[field.name] = value
    return out


def require_positive(value: float | int | None, key: str, *, allow_zero: bool = False,
                     allow_none: bool = False) -> None:
    """A :class:`ConfigError` naming ``key`` unless ``value > 0`` (or ``>= 0`` with ``allow_zero``)."""
    if value is None and allow_none:
        return
    if value < 0 or (value == 0 and not allow_zero):
        raise ConfigError(f"{key} = {value} is impossible: it must be {'>= 0' if allow_zero else '> 0'}")


def _join(where: str, key: str) -> str:
    return key if where == "config" else f"{where}.{key}"


def _deep_copy(data: Mapping[str, Any]) -> dict[str, Any]:
    return {k: _deep_copy(v) if isinstance(v, Mapping) else v for k, v in data.items()}


def _coerce(tp: Any, value: Any, key: str) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for option in (a for a in args if a is not type(None)):
            try:
                return _coerce(option, value, key)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(errors[0])
    if origin is Literal:
        if value not in args:
            raise ConfigError(f"{key} = {value!r} is not allowed: choose one of {list(args)}")
        return value
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{key} must be a list, got {type(value).__name__} {value!r}")
        items = args[:1] * len(value) if len(args) == 2 and args[1] is Ellipsis else args
        if len(items) != len(value):
            raise ConfigError(f"{key} must be a list of {len(items)} values, got {len(value)}")
        return tuple(_coerce(t, v, f"{key}[{i}]") for i, (t, v) in enumerate(zip(items, value)))
    if dataclasses.is_dataclass(tp):
        return load_section(tp, value, key)
    if tp is dict or origin is dict:
        if not isinstance(value, Mapping):
            raise ConfigError(f"{key} must be a table, got {type(value).__name__} {value!r}")
        return _deep_copy(value)
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{key} must be a number, got {type(value).__name__} {value!r}")
        if not math.isfinite(value):
            raise ConfigError(f"{key} = {value} is not finite")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{key} must be an integer, got {type(value).__name__} {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{key} must be true or false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key} must be a string, got {type(value).__name__} {value!r}")
        return value
    raise ConfigError(f"{key}: unsupported type {getattr(tp, '__name__', str(tp))}")
