"""One set of rules for reading a TOML table into a frozen dataclass.

Every config reader of the daemon uses it: the `[daemon]`, `[run]` and `[safety]` tables
(`pi_controller.config`), the hardware rig's device tables
(`pi_controller.hardware_config`), the fake rig's and the simulated rig's parameters
(`pi_controller.rigs.fake`, `sim_bridge.params`). The rules, by the field's annotation:

- `int`: an integer, never a bool;
- `float`: an integer or a float, finite, never a bool; stored as float;
- `bool`: true or false only;
- `str`: a string; `Path`: a string (or a Path, from the command line), stored as Path;
- `tuple[float, float]`: `[low, high]` of two numbers with low < high, stored as floats;
- `X | None`: also None (which only the command line can give: TOML has no null).

A key that is not a field is `WHERE.KEY: unknown key (known: …)`; a field without a
default that is absent is `WHERE.KEY: missing`; a value of the wrong kind is
`WHERE.KEY: must be …, got …`. All are `ConfigError`. `build` then runs the dataclass's
own `check(where)`, if it has one, for the rules between fields. `read_toml` reads a
config file, the same way for every command that takes one.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import typing
from collections.abc import Collection, Mapping
from pathlib import Path
from typing import Any

from pi_controller.errors import ConfigError

_T = typing.TypeVar("_T")


def read_toml(path: Path, option: str = "--config") -> dict[str, Any]:
    """The TOML document at `path`, which the user gave as `option`; a missing file, a
    directory or invalid TOML is a ConfigError naming both."""
    try:
        return tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"{option}: {path} does not exist") from None
    except IsADirectoryError:
        raise ConfigError(f"{option}: {path} is a directory; give the TOML file") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{option}: {path} is not text (TOML is UTF-8)") from None
    except OSError as exc:
        raise ConfigError(f"{option}: cannot read {path} ({exc.strerror or exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{option}: {path} is not valid TOML: {exc}") from None


def field_values(cls: type, table: Mapping[str, Any], where: str, *,
                 skip: Collection[str] = ()) -> dict[str, Any]:
    """The checked keyword arguments of `cls` that `table` gives (fields in `skip` are not
    read from tables, and count as unknown keys)."""
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.name not in skip}
    unknown = sorted(set(table) - set(fields))
    if unknown:
        raise ConfigError(f"{where}.{unknown[0]}: unknown key (known: {', '.join(sorted(fields))})")
    missing = [name for name, f in fields.items() if name not in table
               and f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING]
    if missing:
        raise ConfigError(f"{where}.{missing[0]}: missing")
    return {key: checked_value(value, hints[key], f"{where}.{key}") for key, value in table.items()}


def build(cls: type[_T], table: Mapping[str, Any], where: str) -> _T:
    """`cls(**field_values(cls, table, where))`, then its `check(where)` if it has one."""
    obj = cls(**field_values(cls, table, where))
    check = getattr(obj, "check", None)
    if check is not None:
        check(where)
    return obj


def checked_value(value: Any, kind: Any, key: str) -> Any:
    """`value` as the annotation `kind` wants it, or a ConfigError naming `key`."""
    options = typing.get_args(kind) if typing.get_origin(kind) in (typing.Union, _UnionType) \
        else (kind,)
    if value is None and type(None) in options:
        return None
    for option in options:
        if option is bool and isinstance(value, bool):
            return value
        if isinstance(value, bool):
            continue
        if option is int and isinstance(value, int):
            return value
        if option is float and isinstance(value, int | float):
            if not math.isfinite(value):
                raise ConfigError(f"{key}: must be finite, got {value!r}")
            return float(value)
        if option is str and isinstance(value, str):
            return value
        if option is Path and isinstance(value, str | Path):
            return Path(value)
        if typing.get_origin(option) is tuple:
            return _pair(value, key)
    wanted = " or ".join(_name(o) for o in options if o is not type(None))
    raise ConfigError(f"{key}: must be {wanted}, got {type(value).__name__} {value!r}")


_UnionType = type(int | None)


def _pair(value: Any, key: str) -> tuple[float, float]:
    if not (isinstance(value, list | tuple) and len(value) == 2
            and all(isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
                    for v in value) and value[0] < value[1]):
        raise ConfigError(f"{key}: must be [low, high] with low < high, got {value!r}")
    return float(value[0]), float(value[1])


def _name(kind: Any) -> str:
    if typing.get_origin(kind) is tuple:
        return "[low, high]"
    return {int: "an integer", float: "a number", bool: "true or false", str: "a string",
            Path: "a path"}.get(kind, getattr(kind, "__name__", str(kind)))
