"""Config dataclasses from files and ``section.field=value`` overrides.

Every stage's parameters are one frozen dataclass whose fields may be other
dataclasses (``ExploreConfig.explorer.strategy``, ``robot.camera.width``).
:func:`apply_overrides` sets any of them from a nested mapping (a TOML file
read with the standard library's ``tomllib``, or the ``config`` of a stage's
``result.json``), checking every key and type: an unknown key names the
valid ones, a wrong type names the expected one, both as
:class:`~visnav.errors.InvalidInputError`.

Types understood: ``bool``, ``int``, ``float`` (an int is taken), ``str``,
``tuple[X, ...]`` and ``tuple[X, Y]`` (from a list), ``X | None`` (``None``
from JSON's null or the string ``"none"``), ``dict``, and nested dataclasses
(from a table).
"""

from __future__ import annotations

import dataclasses
import json
import tomllib
import types
import typing
from pathlib import Path
from typing import Any

from visnav.errors import InvalidInputError

__all__ = ["apply_overrides", "config_dict", "load_config_file", "parse_assignments"]


def config_dict(cfg) -> dict:
    """A JSON-ready nested dict of a config dataclass (tuples as lists)."""
    return json.loads(json.dumps(dataclasses.asdict(cfg)))


def _type_name(tp) -> str:
    return getattr(tp, "__name__", None) or str(tp).replace("typing.", "")


def _coerce(value: Any, tp, where: str):
    """``value`` as type ``tp`` (see the module docs), or InvalidInputError."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        if value is None or (isinstance(value, str) and value.lower() == "none" and type(None) in args):
            if type(None) in args:
                return None
        errors = []
        for alt in (a for a in args if a is not type(None)):
            try:
                return _coerce(value, alt, where)
            except InvalidInputError as exc:
                errors.append(str(exc))
        raise InvalidInputError(errors[0] if errors else f"{where}: expected {_type_name(tp)}, got {value!r}")
    if dataclasses.is_dataclass(tp):
        if isinstance(value, dict):
            return apply_overrides(tp(), value, prefix=f"{where}.")
        if dataclasses.is_dataclass(value) and isinstance(value, tp):
            return value
        raise InvalidInputError(f"{where}: expected a table of {tp.__name__} fields, got {value!r}")
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise InvalidInputError(f"{where}: expected a list, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(v, args[0], f"{where}[{i}]") for i, v in enumerate(value))
        if args and len(args) != len(value):
            raise InvalidInputError(f"{where}: expected a list of {len(args)} values, got {value!r}")
        return tuple(_coerce(v, a, f"{where}[{i}]") for i, (v, a) in enumerate(zip(value, args))) if args \
            else tuple(value)
    if origin in (dict,) or tp is dict:
        if not isinstance(value, dict):
            raise InvalidInputError(f"{where}: expected a table, got {value!r}")
        return dict(value)
    if tp is bool:
        if not isinstance(value, bool):
            raise InvalidInputError(f"{where}: expected true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise InvalidInputError(f"{where}: expected an integer, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise InvalidInputError(f"{where}: expected a number, got {value!r}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise InvalidInputError(f"{where}: expected a string, got {value!r}")
        return value
    return value  # a type this loader does not know: taken as it is


def apply_overrides(cfg, overrides: dict, *, prefix: str = ""):
    """A copy of the dataclass ``cfg`` with ``overrides`` (a nested mapping of
    field names to values) applied, checked field by field."""
    if not isinstance(overrides, dict):
        raise InvalidInputError(f"{prefix or 'config'}: expected a table, got {overrides!r}")
    cls = type(cfg)
    hints = typing.get_type_hints(cls)
    fields = {f.name for f in dataclasses.fields(cls) if f.init}
    changes = {}
    for key, value in overrides.items():
        where = f"{prefix}{key}"
        if key not in fields:
            section = prefix.rstrip(".") or cls.__name__
            raise InvalidInputError(f"unknown config key {where!r}; the keys of {section} are: "
                                    f"{', '.join(sorted(fields))}")
        tp = hints[key]
        current = getattr(cfg, key)
        if dataclasses.is_dataclass(current) and isinstance(value, dict):
            changes[key] = apply_overrides(current, value, prefix=f"{where}.")
        else:
            changes[key] = _coerce(value, tp, where)
    return dataclasses.replace(cfg, **changes)


def load_config_file(path: str | Path, stage: str | None = None) -> dict:
    """The nested mapping of a ``.toml`` config file, or the ``config`` of a
    stage's ``result.json`` (so that a run can be repeated from its result);
    with ``stage``, a result file of another stage is refused."""
    p = Path(path)
    if not p.is_file():
        raise InvalidInputError(f"config file {p} does not exist")
    try:
        if p.suffix == ".json":
            data = json.loads(p.read_text())
            if not isinstance(data, dict) or not isinstance(data.get("config"), dict):
                raise InvalidInputError(f"{p} is not a visnav result file (it has no 'config' table)")
            if stage is not None and data.get("stage") not in (None, stage):
                raise InvalidInputError(f"{p} is the result of '{data.get('stage')}', not of '{stage}'")
            return data["config"]
        return tomllib.loads(p.read_text())
    except (tomllib.TOMLDecodeError, json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InvalidInputError(f"cannot read config file {p}: {exc}") from exc


def parse_assignments(items: list[str]) -> dict:
    """``["explorer.strategy=information-gain", "robot.camera.width=640"]``
    as a nested mapping; each value is read as a TOML value (``640``,
    ``true``, ``[0.8, 1.0]``, ``"text"``), else taken as a plain string."""
    out: dict = {}
    for item in items:
        key, sep, raw = item.partition("=")
        key = key.strip()
        if not sep or not key or any(not part for part in key.split(".")):
            raise InvalidInputError(f"--set takes section.field=value, got {item!r}")
        try:
            value = tomllib.loads(f"v = {raw}")["v"]
        except tomllib.TOMLDecodeError:
            value = raw
        node = out
        parts = key.split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise InvalidInputError(f"--set {item!r} conflicts with another --set of {part!r}")
        node[parts[-1]] = value
    return out


def merge(base: dict, extra: dict) -> dict:
    """``extra`` merged into a copy of ``base``, table by table."""
    out = dict(base)
    for k, v in extra.items():
        out[k] = merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out
