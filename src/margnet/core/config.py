"""Dataclass configs loadable from TOML or JSON, with strict key checking.

Every stage keeps its knobs in a (possibly nested) dataclass. :func:`from_dict`
builds one from a plain mapping and rejects unknown keys and wrong types with a
one-line :class:`~margnet.core.errors.ConfigError`; :func:`to_dict` gives the mapping
back (recorded in every output file).
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
import tomllib
import types
import typing
from pathlib import Path
from typing import Any, TypeVar

from margnet.core.errors import ConfigError

T = TypeVar("T")
#: Largest magnitude any config number may have: beyond it a value is a typo, not a setting
#: (``1e300`` s of data, a ``1e30`` gain); keys with a physical limit check tighter bounds.
MAX_ABS_NUMBER = 1e15
#: Integers (seeds, counts) must fit in 64 bits.
MAX_ABS_INT = 2**64 - 1


def to_dict(cfg) -> dict[str, Any]:
    """Plain (JSON-ready) dict of a config dataclass, recursively."""
    return json_plain(dataclasses.asdict(cfg))


def json_default(o):
    """``default=`` for :func:`json.dumps`: numpy arrays -> lists, numpy scalars -> numbers, paths -> str.

    Raises
    ------
    TypeError
        For any other type, naming it.
    """
    import numpy as np

    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"{type(o).__name__} is not JSON-able")


def json_plain(obj, allow_nan: bool = True):
    """``obj`` in plain JSON types (through :func:`json_default`); ``allow_nan=False`` rejects NaN/inf."""
    return json.loads(json.dumps(obj, default=json_default, allow_nan=allow_nan))


def _coerce(value, tp, where: str):
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected a table, got {type(value).__name__}")
        return from_dict(tp, value, where)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return _coerce(value, a, where)
            except ConfigError as e:
                errors.append(str(e))
        raise ConfigError(errors[0] if errors else f"{where}: invalid value {value!r}")
    if origin is typing.Literal:
        if value not in args:
            raise ConfigError(f"{where}: {value!r} is not one of {', '.join(map(repr, args))}")
        return value
    if origin in (list, tuple):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected a list, got {type(value).__name__}")
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(value) != len(args):
                raise ConfigError(f"{where}: expected {len(args)} items, got {len(value)}")
            return tuple(_coerce(v, a, f"{where}[{i}]") for i, (v, a) in enumerate(zip(value, args, strict=True)))
        inner = args[0] if args else Any
        seq = [_coerce(v, inner, f"{where}[{i}]") for i, v in enumerate(value)]
        return tuple(seq) if origin is tuple else seq
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected a table, got {type(value).__name__}")
        vt = args[1] if len(args) == 2 else Any
        return {str(k): _coerce(v, vt, f"{where}.{k}") for k, v in value.items()}
    if tp is Any:
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: expected a number, got {value!r}")
        return _finite(value, where)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected an integer, got {value!r}")
        if abs(value) > MAX_ABS_INT:
            raise ConfigError(f"{where}: {value} is out of range (at most 64 bits)")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true/false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {value!r}")
        return value
    return value


def _finite(value: int | float, where: str) -> float:
    """``value`` as a float, or a ConfigError naming ``where``: NaN, inf and absurd magnitudes are rejected."""
    try:
        f = float(value)
    except OverflowError:  # an integer too large for a float
        f = math.inf
    if not math.isfinite(f):
        shown = value if isinstance(value, float) else "a number too large for a float"
        raise ConfigError(f"{where}: must be a finite number, got {shown}")
    if abs(f) > MAX_ABS_NUMBER:
        raise ConfigError(f"{where}: {f:g} is out of range (|value| <= {MAX_ABS_NUMBER:g})")
    return f


def _qualified(where: str, message: str, names) -> str:
    """``where.key ...`` when ``message`` starts with one of the dataclass's keys, else ``where: message``."""
    own = where.rsplit(".", 1)[-1]
    for sep in (": ", "."):  # the dataclass named its own section ("fast: ..." inside "train.fast")
        if message.startswith(own + sep):
            message = message[len(own) + len(sep):]
            break
    m = re.match(r"[A-Za-z_]\w*(?=[ :.])", message)
    if m and m.group() in names:
        return f"{where}.{message}"
    return f"{where}: {message}"


def from_dict(cls: type[T], data: dict[str, Any], where: str = "config") -> T:
    """Build dataclass ``cls`` from ``data``; missing keys keep their defaults.

    Every number must be finite and at most :data:`MAX_ABS_NUMBER` in magnitude (integers:
    64 bits). Errors raised by the dataclass's ``__post_init__`` (``ValueError``,
    ``TypeError``, or a :class:`ConfigError` without a file) are re-raised with ``where``
    in front, as ``where.key ...`` when the message starts with one of its keys.

    Raises
    ------
    ConfigError
        On unknown keys, values of the wrong type or out of range, naming the dotted key.
    """
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a table, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(
            f"{where}: unknown key {unknown[0]!r} (valid: {', '.join(sorted(fields))})"
        )
    kwargs = {k: _coerce(v, hints[k], f"{where}.{k}") for k, v in data.items()}
    try:
        obj = cls(**kwargs)
    except ConfigError as e:
        if e.path is not None:
            raise
        raise ConfigError(_qualified(where, str(e), fields)) from None
    except (ValueError, TypeError) as e:
        raise ConfigError(_qualified(where, str(e), fields)) from None
    return obj


def read_config_file(path: str | Path, what: str = "config") -> dict[str, Any]:
    """Parse a ``.json`` file (by its suffix) or a TOML file (anything else) into a plain dict.

    Parameters
    ----------
    path : str or Path
        The file.
    what : str
        What the file is, for the error messages (``"config"``, ``"mapping file"``).

    Raises
    ------
    ConfigError
        One line naming the file: unreadable, not valid TOML/JSON, or not a table at the top.
    """
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as e:
        raise ConfigError(f"cannot read {what}: {e.strerror}", p) from None
    try:
        if p.suffix.lower() == ".json":
            data = json.loads(raw)
        else:
            data = tomllib.loads(raw.decode("utf-8"))
    except (json.JSONDecodeError, tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise ConfigError(f"not valid {p.suffix.lstrip('.') or 'TOML'}: {e}", p) from None
    if not isinstance(data, dict):
        raise ConfigError(f"{what} must be a table", p)
    return data


def load_config(cls: type[T], path: str | Path, section: str | None = None) -> T:
    """Load ``cls`` from a ``.toml`` or ``.json`` file.

    With ``section``, the file's ``[section]`` table when it has one, else its top level.
    """
    p = Path(path)
    data = read_config_file(p)
    where = "config"
    if section is not None and section in data:
        data, where = data[section], section
    try:
        return from_dict(cls, data, where=where)
    except ConfigError as e:
        raise ConfigError(str(e), p) from None
