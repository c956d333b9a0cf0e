"""Strict configuration files: YAML or TOML into frozen dataclasses, an unknown key an error.

Shared by the scene configs (:mod:`heteronav.sim.config`) and the mission config
(:mod:`heteronav.mission.config`), so both read, check and report the same way.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from pathlib import Path

from heteronav.errors import InputError


def one_line(exc: Exception) -> str:
    """A parser error on one line: YAML's problem and position, or the message with its breaks joined."""
    mark = getattr(exc, "problem_mark", None)
    problem = getattr(exc, "problem", None)
    if mark is not None and problem:
        return f"{type(exc).__name__}: {problem} at line {mark.line + 1}, column {mark.column + 1}"
    return f"{type(exc).__name__}: {' '.join(str(exc).split())}"


def read_config_file(path, what: str = "config") -> dict:
    """The table of a ``.yaml``/``.yml`` or ``.toml`` file, as a plain dict.

    Raises
    ------
    InputError
        Naming ``what``, for a missing, non-UTF-8 or unparsable file or another suffix.
    """
    p = Path(path)
    if not p.is_file():
        raise InputError(f"{what}: no such file {str(p)!r}")
    try:
        text = p.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise InputError(f"{what}: {p.name!r} is not UTF-8 text (byte {exc.start}: {exc.reason})") from None
    try:
        if p.suffix in (".yaml", ".yml"):
            import yaml

            data = yaml.safe_load(text) or {}
        elif p.suffix == ".toml":
            try:
                import tomllib
            except ModuleNotFoundError:  # Python 3.10
                import tomli as tomllib
            data = tomllib.loads(text)
        else:
            raise InputError(f"{what}: expected a .yaml, .yml or .toml file, got {p.name!r}")
    except InputError:
        raise
    except Exception as exc:  # parser errors of either format
        raise InputError(f"{what}: cannot parse {p.name!r} ({one_line(exc)})") from None
    if not isinstance(data, dict):
        raise InputError(f"{what}: {p.name!r} must hold a table of keys, got {type(data).__name__}")
    return data


def deep_merge(base: dict, override: dict) -> dict:
    """``base`` with ``override``'s keys replacing its own, nested tables merged key by key."""
    out = dict(base)
    for k, v in override.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = deep_merge(out[k], v)
        else:
            out[k] = v
    return out


def _number_tuple(path: str, value, args: tuple) -> tuple:
    """``value`` (a list or tuple) as a tuple of the hint's item type, of the length the hint fixes."""
    n = None if not args or Ellipsis in args else len(args)
    item = args[0] if args else float
    if item not in (int, float, str):
        item = float
    kind = {int: "integers", float: "numbers", str: "strings"}[item]
    what = f"a list of {n} {kind}" if n is not None else f"a list of {kind}"
    if not isinstance(value, (list, tuple)):
        raise InputError(f"{path}: expected {what}, got {value!r}")
    try:
        vals = tuple(item(v) for v in value)
    except (TypeError, ValueError):
        raise InputError(f"{path}: expected {what}, got {value!r}") from None
    if n is not None and len(vals) != n:
        raise InputError(f"{path}: expected {what}, got {len(vals)}")
    if item is float and not all(math.isfinite(v) for v in vals):
        raise InputError(f"{path}: expected finite numbers, got {value!r}")
    return vals


def build_strict(cls, data: dict, where: str = "", what: str = "config"):
    """Build the frozen dataclass ``cls`` from a plain dict, nested dataclasses from nested tables.

    Unknown keys are errors naming their dotted path; scalars are converted to the field's type
    (``int``, ``float``, ``str``; ``bool`` must be a boolean); tuples of numbers or strings keep the
    hint's length. Optional fields (``X | None``) take ``None`` or an ``X``.
    """
    if not isinstance(data, dict):
        raise InputError(f"{where or what}: expected a table of keys, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    known = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - known)
    if unknown:
        raise InputError(f"{where + '.' if where else ''}{unknown[0]}: unknown key in {what} "
                         f"(known: {', '.join(sorted(known))})")
    kwargs = {}
    for key, value in data.items():
        hint = hints[key]
        path = f"{where}.{key}" if where else key
        args = typing.get_args(hint)
        if type(None) in args and len(args) == 2:  # Optional[X]
            if value is None:
                kwargs[key] = None
                continue
            hint = next(a for a in args if a is not type(None))
        if dataclasses.is_dataclass(hint):
            kwargs[key] = build_strict(hint, value, path, what)
        elif typing.get_origin(hint) is tuple:
            kwargs[key] = _number_tuple(path, value, typing.get_args(hint))
        elif hint is bool:
            if not isinstance(value, bool):
                raise InputError(f"{path}: expected true or false, got {value!r}")
            kwargs[key] = value
        elif hint in (int, float, str):
            if isinstance(value, bool) and hint is not str:
                raise InputError(f"{path}: expected {hint.__name__}, got {value!r}")
            try:
                kwargs[key] = hint(value)
            except (TypeError, ValueError, OverflowError):
                raise InputError(f"{path}: expected {hint.__name__}, got {value!r}") from None
            if hint is int and isinstance(value, float) and value != int(value):
                raise InputError(f"{path}: expected a whole number, got {value!r}")
            if hint is float and not math.isfinite(kwargs[key]):  # NaN / inf: never a meaningful setting
                raise InputError(f"{path}: expected a finite number, got {value!r}")
        else:
            kwargs[key] = value
    return cls(**kwargs)


def to_plain(obj):
    """A dataclass (nested) as plain dicts, lists and scalars (tuples as lists), for TOML/JSON."""
    if dataclasses.is_dataclass(obj):
        return {f.name: to_plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, (list, tuple)):
        return [to_plain(v) for v in obj]
    return obj


def toml_text(data: dict, prefix: str = "") -> str:
    """Render a nested dict (scalars, lists, tables; ``None`` left out as a comment) as TOML."""
    lines, tables = [], []
    for k, v in data.items():
        if isinstance(v, dict):
            tables.append((k, v))
        elif v is None:
            lines.append(f"# {k} = (not set: the default applies)")
        else:
            lines.append(f"{k} = {_toml_value(v)}")
    out = "\n".join(lines)
    for k, v in tables:
        name = f"{prefix}.{k}" if prefix else k
        body = toml_text(v, name)
        out += ("\n\n" if out else "") + f"[{name}]\n" + body
    return out


def _toml_value(v) -> str:
    import json

    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(float(v)) if isinstance(v, float) else str(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise InputError(f"config: cannot write {type(v).__name__} to TOML")


__all__ = ["build_strict", "deep_merge", "one_line", "read_config_file", "to_plain", "toml_text"]
