"""Command-line pieces both CLIs share (`g2p`, `g2p-pi`): a parser whose every mistake is
one line on stderr, and argument types that check numbers before anything runs."""

from __future__ import annotations

import argparse
import difflib
import re
import sys
import tomllib
from collections.abc import Callable
from typing import Any, NoReturn


def version_line(prog: str) -> str:
    """`PROG VERSION (wire protocol N)`, for --version."""
    from protocol import __version__
    from protocol.messages import PROTOCOL_VERSION

    return f"{prog} {__version__} (wire protocol {PROTOCOL_VERSION})"


class VersionAction(argparse.Action):
    """`--version`: prints `version_line(parser.prog)` and exits. The line is made only when
    asked for (it imports the message schemas, and with them numpy), so building a parser
    stays cheap."""

    def __init__(self, option_strings: list[str], dest: str = argparse.SUPPRESS,
                 default: str = argparse.SUPPRESS,
                 help: str = "show the version and the wire protocol's, and exit") -> None:
        super().__init__(option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace,
                 values: object, option_string: str | None = None) -> NoReturn:
        print(version_line(parser.prog))
        parser.exit()


#: argparse's message for a word that is none of a subcommand's choices (quoted or not,
#: as Python versions differ).
_INVALID_CHOICE = re.compile(r"invalid choice: '?(?P<word>[^' ]*)'? \(choose from (?P<choices>.*)\)")


class OneLineParser(argparse.ArgumentParser):
    """An ArgumentParser that reports a mistake as one line, `PROG: error: ... (see PROG -h)`,
    exit status 2, instead of the usage block and the error. Subparsers inherit it. A
    mistyped subcommand or choice is answered with the closest one ("did you mean")."""

    def error(self, message: str) -> NoReturn:
        print(f"{self.prog}: error: {did_you_mean(message)} (see `{self.prog} --help`)",
              file=sys.stderr)
        raise SystemExit(2)


def did_you_mean(message: str) -> str:
    """argparse's "invalid choice" message with the closest choice named instead of the
    whole list (which, for `g2p`, is two dozen commands long); any other message as it is."""
    match = _INVALID_CHOICE.search(message)
    if match is None:
        return message
    word = match["word"]
    choices = [c.strip(" '") for c in match["choices"].split(",")]
    close = difflib.get_close_matches(word, choices, n=1, cutoff=0.6)
    if close:
        return f"{message[:match.start()]}invalid choice: {word!r}; did you mean {close[0]!r}?"
    return message


def number(kind: type[int] | type[float], *, low: float | None = None, high: float | None = None,
           low_open: bool = False) -> Callable[[str], int | float]:
    """An argparse type: `kind` within [low, high] (or (low, high] with `low_open`), finite."""

    def parse(text: str) -> int | float:
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not {_name(kind)}") from None
        if value != value or value in (float("inf"), float("-inf")):
            raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
        if low is not None and (value <= low if low_open else value < low):
            raise argparse.ArgumentTypeError(f"{text} is too small: {_bounds(low, high, low_open)}")
        if high is not None and value > high:
            raise argparse.ArgumentTypeError(f"{text} is too large: {_bounds(low, high, low_open)}")
        return value

    parse.__name__ = _name(kind)  # argparse names the type in its messages
    return parse


def _name(kind: type) -> str:
    return "a whole number" if kind is int else "a number"


def _bounds(low: float | None, high: float | None, low_open: bool) -> str:
    if high is None:
        return f"must be {'>' if low_open else '≥'} {low:g}"
    if low is None:
        return f"must be ≤ {high:g}"
    return f"must be in {'(' if low_open else '['}{low:g}, {high:g}]"


#: Common shapes.
positive_float = number(float, low=0.0, low_open=True)
non_negative_int = number(int, low=0)
positive_int = number(int, low=1)
seed_int = number(int, low=0, high=2**32 - 1)  # numpy seeds, and what the sessions record


_KEY = re.compile(r"[a-z][a-z0-9_]*")


def key_value(text: str) -> tuple[str, str]:
    """An argparse type: `KEY=VALUE` (KEY lower case, digits and `_`) as (KEY, VALUE text).

    The VALUE stays text: the side that knows the key's type reads it (`typed_value`), so a
    host can pass a simulated rig's parameter on without importing the rig."""
    key, sep, value = text.partition("=")
    if not sep or not _KEY.fullmatch(key) or not value:
        raise argparse.ArgumentTypeError(f"{text!r} is not KEY=VALUE (e.g. belt_friction_n=0.45)")
    return key, value


def typed_value(text: str) -> Any:
    """The value a TOML file would hold for `key = <text>` (`100` an int, `100.0` a float,
    `true` a bool), or the text itself when it is no TOML value (`implicit`, a bare word)."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text
