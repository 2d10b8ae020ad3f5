"""The settings of closed-loop runs, `--feedback pid[:P,I,D]` and `--delay-ms` (no numpy or
torch here: the command line shows the defaults without importing them; the run option
itself is host_learner.feedback's)."""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass

from host_learner.settings import SettingError, check, setting
from protocol.limits import (
    FEEDBACK_D_MAX_S,
    FEEDBACK_I_MAX_PER_S,
    FEEDBACK_MAX_DELAY_TICKS,
    FEEDBACK_P_MAX,
)

#: The authors' gains P (dimensionless), I (1/s), D (s): what `--feedback pid` means.
DEFAULT_GAINS = (4.0, 5.0, 0.05)
GAIN_NAMES = ("P", "I", "D")
#: Upper bound of each gain, the protocol's (the lower bound is 0).
GAIN_MAX = (FEEDBACK_P_MAX, FEEDBACK_I_MAX_PER_S, FEEDBACK_D_MAX_S)


def _gain_problem(gains: tuple[float, ...]) -> str | None:
    """Why `gains` (P, I, D) are not the protocol's, or None."""
    for name, value, high in zip(GAIN_NAMES, gains, GAIN_MAX, strict=True):
        if not (math.isfinite(value) and 0.0 <= value <= high):
            return f"{name} {value:g} is outside the protocol's 0..{high:g}"
    return None


def parse_pid(text: str) -> tuple[float, float, float]:
    """`--feedback`'s value: `pid` (the default gains) or `pid:P,I,D` (three numbers within
    the protocol's bounds); an argparse error naming what is wrong otherwise."""
    word, colon, rest = text.partition(":")
    if word != "pid":
        raise argparse.ArgumentTypeError(f"{text!r}: the controller must be pid (pid or "
                                         "pid:P,I,D, e.g. pid:4,5,0.05)")
    if not colon:
        return DEFAULT_GAINS
    parts = rest.split(",")
    if len(parts) != 3:
        raise argparse.ArgumentTypeError(f"{text!r}: pid: takes three gains P,I,D, got "
                                         f"{len(parts)}")
    try:
        gains = tuple(float(part) for part in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: the gains P,I,D must be numbers") from None
    problem = _gain_problem(gains)
    if problem:
        raise argparse.ArgumentTypeError(f"{text!r}: {problem}")
    return gains  # type: ignore[return-value]


def delay_ticks(delay_ms: float, rate_hz: float) -> int:
    """`delay_ms` in whole ticks at `rate_hz`, to the nearest (a half rounds up)."""
    return math.floor(delay_ms * rate_hz / 1000.0 + 0.5)


@dataclass(frozen=True)
class FeedbackSettings:
    """Whether runs on desired kinematics are closed loop, and with what (session.json)."""

    pid: tuple[float, float, float] | None = setting(
        None, "closed loop: the Pi's loop corrects the map's desired angles by a PID on the "
              "measured ones every tick; pid: the gains P 4, I 5 /s, D 0.05 s, or pid:P,I,D "
              "(docs/protocol.md §8.1)",
        flag="--feedback", parse=parse_pid, metavar="pid[:P,I,D]")
    delay_ms: float = setting(0.0, "sensor delay injected into the feedback, ms, rounded to "
                                   "whole ticks at the run's rate (needs --feedback)", low=0.0,
                                   metavar="MS")

    def __post_init__(self) -> None:
        check(self)
        if self.pid is not None:
            problem = _gain_problem(self.pid)
            if problem:
                raise SettingError("pid", self.pid, problem)
        elif self.delay_ms > 0:
            raise SettingError("delay_ms", self.delay_ms, "delays the feedback: give --feedback "
                                                          "too (an open-loop run has none)")

    def ticks(self, rate_hz: float) -> int:
        """The injected delay in ticks at `rate_hz`."""
        return delay_ticks(self.delay_ms, rate_hz)

    def check_rate(self, rate_hz: float) -> None:
        """A SettingError (`delay_ms`) if the delay is over the protocol's
        FEEDBACK_MAX_DELAY_TICKS ticks at `rate_hz`."""
        ticks = self.ticks(rate_hz)
        if ticks > FEEDBACK_MAX_DELAY_TICKS:
            raise SettingError("delay_ms", self.delay_ms,
                               f"is {ticks} ticks at {rate_hz:g} Hz, over the protocol's "
                               f"{FEEDBACK_MAX_DELAY_TICKS} (at most "
                               f"{(FEEDBACK_MAX_DELAY_TICKS + 0.5) * 1000 / rate_hz:.0f} ms)")


#: FeedbackSettings' options, on every command that runs desired kinematics through a map.
FEEDBACK_OPTIONS = ("pid", "delay_ms")


def add_feedback_args(parser: argparse.ArgumentParser) -> None:
    """--feedback and --delay-ms."""
    from host_learner.settings import add_options

    add_options(parser, FeedbackSettings, ("pid",), default_note="off")
    add_options(parser, FeedbackSettings, ("delay_ms",))


def feedback_from_args(args: argparse.Namespace, rate_hz: float) -> FeedbackSettings:
    """The feedback settings of the options given, for runs at `rate_hz` (Hz); a rule they
    break, the delay's ticks at that rate included, is a ConfigError naming the option."""
    from host_learner.errors import ConfigError
    from host_learner.settings import flag_of, from_args

    settings = from_args(FeedbackSettings(), args, FEEDBACK_OPTIONS)
    try:
        settings.check_rate(rate_hz)
    except SettingError as exc:
        raise ConfigError(f"{flag_of(FeedbackSettings, exc.name)} {exc.value:g}: {exc.why}") from None
    return settings
