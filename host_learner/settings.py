"""Settings that check themselves and make their own command-line options.

A settings class is a frozen dataclass whose fields are declared with `setting(...)`: the
default, the help text with its unit, and the rule every value must meet. That one
declaration is the source of truth for everything else:

    check(obj)                    every field against its rule (each class's __post_init__)
    read(cls, data)               what a session recorded (JSON), back to the class: nested
                                  settings, tuples; a wrong key or type is a ConfigError
    add_options(parser, cls, …)   argparse options of the named fields: typed, bounded, the
                                  default and unit in the help
    from_args(base, args, …)      `base` with the options that were given

A value the command line names is checked twice: by its argparse type while parsing (one
line naming the option, exit 2) and by the class. A rule across fields (LOW below HIGH) is
the class's own, raised as a `SettingError` naming the field; `from_args` turns that into
the option's name and the value that was given.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import types
import typing
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field, fields
from typing import Any, TypeVar

from host_learner.errors import ConfigError

T = TypeVar("T")


class SettingError(ConfigError):
    """A setting's value breaks a rule: `name` (the field), `value`, and `why` in words."""

    def __init__(self, name: str, value: Any, why: str) -> None:
        super().__init__(f"{name} {_shown(value)}: {why}")
        self.name, self.value, self.why = name, value, why


@dataclass(frozen=True)
class Rule:
    """What a setting's value must be, and how the command line names it."""

    help: str
    low: float | None = None
    high: float | None = None
    low_open: bool = False  #: low itself is not allowed
    choices: tuple[str, ...] | None = None
    flag: str | None = None  #: the option's name (default: --field-name)
    alias: str | None = None  #: an older name of the option, still accepted (not shown)
    #: the option's argparse type, for a value the field's type and bounds cannot spell
    #: (e.g. `pid:4,5,0.05`); it takes the whole word and raises ArgumentTypeError
    parse: Callable[[str], Any] | None = None
    metavar: str | tuple[str, ...] | None = None

    def bounds(self) -> str:
        """The allowed range in words ("≥ 1", "in (0, 1]")."""
        if self.low is not None and self.high is not None:
            return f"in {'(' if self.low_open else '['}{self.low:g}, {self.high:g}]"
        if self.low is not None:
            return f"{'>' if self.low_open else '≥'} {self.low:g}"
        return f"≤ {self.high:g}" if self.high is not None else "finite"


NO_RULE = Rule("")  #: a field declared without `setting`: only its type is checked


def setting(default: Any, help: str, **rule: Any) -> Any:
    """A dataclass field with its rule (see `Rule`); `default` may be a zero-argument
    callable for a mutable or nested default."""
    metadata = {"rule": Rule(help, **rule)}
    if callable(default) and not isinstance(default, type):
        return field(default_factory=default, metadata=metadata)
    return field(default=default, metadata=metadata)


def rule_of(cls: type, name: str) -> Rule:
    """The rule of field `name` of settings class `cls`."""
    for f in fields(cls):
        if f.name == name:
            rule: Rule = f.metadata["rule"]
            return rule
    raise KeyError(name)


# -- checking ---------------------------------------------------------------------------------


def check(obj: Any) -> None:
    """Check every field of `obj`: its type, and the bounds or choices of its rule."""
    hints = _hints(type(obj))
    for f in fields(obj):
        _check_value(f.name, getattr(obj, f.name), hints[f.name], f.metadata.get("rule", NO_RULE))


def _check_value(name: str, value: Any, hint: Any, rule: Rule) -> None:
    kind, optional, length = _shape(hint)
    if value is None:
        if not optional:
            raise SettingError(name, value, f"must be {_kind_name(kind)}")
        return
    if length:
        if not isinstance(value, tuple) or (length > 0 and len(value) != length):
            raise SettingError(name, value, f"must be {length if length > 0 else 'a list of'} "
                                            "values")
        for item in value:
            try:
                _check_value(name, item, kind, rule)
            except SettingError as exc:  # name the whole value
                raise SettingError(name, value, exc.why) from None
        return
    if not _is_kind(value, kind):
        raise SettingError(name, value, f"must be {_kind_name(kind)}")
    if kind in (int, float):
        _check_number(name, value, rule)
    elif rule.choices is not None and value not in rule.choices:
        raise SettingError(name, value, f"must be one of {', '.join(rule.choices)}")


def _check_number(name: str, value: float, rule: Rule) -> None:
    low, high = rule.low, rule.high
    if (not math.isfinite(value) or (low is not None and (value <= low if rule.low_open else value < low))
            or (high is not None and value > high)):
        raise SettingError(name, value, f"must be {rule.bounds()}")


# -- reading what a session recorded ----------------------------------------------------------


def read(cls: type[T], data: Any, *, ignore: Iterable[str] = ()) -> T:
    """The settings `data` (a JSON object) records: nested settings through their class's
    `from_dict`, lists back to tuples, ints to floats where a float is declared. A field
    `data` lacks takes its default (it was recorded before the field existed); a key that
    is no field (and not in `ignore`) or a value of the wrong type is a ConfigError."""
    if not isinstance(data, dict):
        raise ConfigError(f"{cls.__name__} settings must be an object, got {_shown(data)}")
    hints = _hints(cls)
    names = {f.name for f in fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(data) - names - set(ignore))
    if unknown:
        raise ConfigError(f"{unknown[0]!r} is no setting of {cls.__name__}")
    values = {name: _from_json(name, data[name], hints[name]) for name in names if name in data}
    return cls(**values)


def _from_json(name: str, value: Any, hint: Any) -> Any:
    if dataclasses.is_dataclass(hint):
        reader = getattr(hint, "from_dict", None)
        return reader(value) if reader is not None else read(hint, value)  # type: ignore[arg-type]
    kind, _, length = _shape(hint)
    if length and isinstance(value, list):
        return tuple(_from_json(name, v, kind) for v in value)
    if kind is float and _is_kind(value, int):
        return float(value)
    return value  # the class's check names a wrong type


# -- comparing recorded settings --------------------------------------------------------------


_MISSING = object()


def flatten(data: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested dicts as one dict of dotted keys ({"search": {"a": 1}} → {"search.a": 1})."""
    out: dict[str, Any] = {}
    for key, value in data.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict) and value:
            out.update(flatten(value, name + "."))
        else:
            out[name] = value
    return out


def differing_keys(recorded: dict[str, Any], asked: dict[str, Any]) -> list[str]:
    """Dotted keys whose values differ between two plans (or that only one has)."""
    a, b = flatten(recorded), flatten(asked)
    return sorted(k for k in a.keys() | b.keys() if a.get(k, _MISSING) != b.get(k, _MISSING))


def changed(recorded: dict[str, Any], default: dict[str, Any]) -> dict[str, Any]:
    """The dotted keys of `recorded` whose values differ from `default`'s, with their
    recorded values."""
    flat = flatten(recorded)
    return {k: flat.get(k) for k in differing_keys(default, recorded) if k in flat}


# -- the command line -------------------------------------------------------------------------


def add_options(parser: argparse.ArgumentParser | Any, cls: type, names: Iterable[str], *,
                base: Any = None, default_note: str | None = None) -> None:
    """An option for each field in `names` of `cls`, typed and bounded by its rule; its
    default (shown in the help) is `base`'s value, or the class's. The parsed value is None
    when the option is not given, so `from_args` keeps `base`'s value; `default_note`
    replaces the shown default (e.g. "that session's")."""
    hints = _hints(cls)
    defaults = base if base is not None else cls()
    for name in names:
        rule = rule_of(cls, name)
        kind, _, length = _shape(hints[name])
        shown = default_note or _shown(getattr(defaults, name))
        kwargs: dict[str, Any] = {"dest": dest_of(cls, name), "default": None, "metavar": rule.metavar,
                                  "help": f"{rule.help} (default {shown})".replace("%", "%%")}
        if rule.parse is not None:
            kwargs["type"] = rule.parse
            length = 0  # one word, whatever the field holds
        elif kind is bool:  # --name / --no-name
            kwargs["action"] = argparse.BooleanOptionalAction
            del kwargs["metavar"]
        elif kind in (int, float):
            kwargs["type"] = _number_type(kind, rule)
        elif rule.choices is not None:
            kwargs["choices"] = rule.choices
        if length:
            kwargs["nargs"] = length if length > 0 else "+"
        parser.add_argument(flag_of(cls, name), **kwargs)
        alias = rule_of(cls, name).alias
        if alias is not None:  # the same option under its older name, not in --help
            parser.add_argument(alias, **{**kwargs, "help": argparse.SUPPRESS})


def from_args(base: T, args: argparse.Namespace, names: Iterable[str], **fixed: Any) -> T:
    """`base` with every option of `names` that was given (and the `fixed` values); a rule
    the result breaks is a ConfigError naming the field's option and its value."""
    cls = type(base)
    given = dict(fixed)
    for name in names:
        value = getattr(args, dest_of(cls, name), None)
        if value is None:
            continue
        given[name] = tuple(value) if isinstance(value, list) else value
    try:
        return dataclasses.replace(base, **given)  # type: ignore[type-var]
    except SettingError as exc:
        if exc.name not in {f.name for f in fields(cls)}:  # type: ignore[arg-type]
            raise
        raise ConfigError(f"{flag_of(cls, exc.name)} {_shown(exc.value)}: {exc.why}") from None


def flag_of(cls: type, name: str) -> str:
    """The command-line option of field `name`."""
    return rule_of(cls, name).flag or "--" + name.replace("_", "-")


def dest_of(cls: type, name: str) -> str:
    """The argparse destination of field `name`'s option."""
    return flag_of(cls, name).lstrip("-").replace("-", "_")


def _number_type(kind: type, rule: Rule) -> Callable[[str], Any]:
    from protocol.cli_args import number

    return number(kind, low=rule.low, high=rule.high, low_open=rule.low_open)


# -- types ------------------------------------------------------------------------------------


def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _shape(hint: Any) -> tuple[Any, bool, int]:
    """(element type, None allowed, tuple length: 0 for no tuple, -1 for any) of a field's
    type."""
    optional = False
    if isinstance(hint, types.UnionType) or typing.get_origin(hint) is typing.Union:
        members = [a for a in typing.get_args(hint) if a is not type(None)]
        optional, hint = True, members[0]
    if typing.get_origin(hint) is tuple:
        items = typing.get_args(hint)
        return items[0], optional, -1 if items[-1] is Ellipsis else len(items)
    return hint, optional, 0


def _is_kind(value: Any, kind: Any) -> bool:
    if kind is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if kind is int:
        return isinstance(value, int) and not isinstance(value, bool)
    return isinstance(value, kind)


def _kind_name(kind: Any) -> str:
    return {int: "a whole number", float: "a number", str: "text", bool: "true or false"}.get(
        kind, getattr(kind, "__name__", str(kind)))


def _shown(value: Any) -> str:
    if isinstance(value, (tuple, list)):
        return " ".join(_shown(v) for v in value)
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)
