"""`g2p`: the researcher's command line. Each subcommand lives in host_learner/commands/.

Errors the learner raises on purpose (`LearnerError`) become one line on stderr,
`g2p: error: <message>`, and exit status 1; `--debug` re-raises them with a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import os
import select
import shlex
import signal
import sys
from collections.abc import Sequence
from types import FrameType
from typing import Any, NamedTuple

from host_learner.errors import LearnerError, Terminated
from protocol.cli_args import OneLineParser, VersionAction


class Command(NamedTuple):
    """One `g2p` subcommand: where its parser is built, and its line in `g2p --help`."""

    name: str
    module: str  #: the module under host_learner/commands/ whose `register` adds it
    help: str
    group: str  #: its heading in `g2p --help` (GROUPS)
    listed: bool = True  #: False: an old name kept working, not shown in `g2p --help`


#: The headings of `g2p --help`, in order.
GROUPS = ("the rig", "experiments", "sessions and maps")

#: Every subcommand, in the order of `g2p --help` within its group. A new command is one
#: line here plus a module with `register(subparsers)`, which adds the command's parser
#: without a `help=` (it comes from this table). Only the module of the command being run
#: is imported, so `g2p --help` and every other command start fast. `track` and `perturb`
#: are movements in the air, `g2p air track` and `g2p air perturb`; their old top-level
#: names still work.
COMMANDS: tuple[Command, ...] = (
    Command("sim", "sim", "a simulated daemon with keys, for every other command, until Ctrl-C",
            "the rig"),
    Command("keys", "keys", "CURVE keys of this host", "the rig"),
    Command("status", "status", "the daemon's identity, state and runs", "the rig"),
    Command("monitor", "monitor", "live view of the telemetry stream", "the rig"),
    Command("abort", "stop", "stop the run in progress", "the rig"),
    Command("estop", "stop", "latch the e-stop: stop any run, outputs off, refuse new runs",
            "the rig"),
    Command("clear-estop", "stop", "unlatch the e-stop (outputs stay off until the next run)",
            "the rig"),
    Command("bringup", "bringup", "a new rig, one guided pass: devices, calibration, lag, "
                                  "cycle and belt directions", "the rig"),
    Command("calibrate", "calibrate", "zero the joints, check directions, find limits", "the rig"),
    Command("jog", "jog", "drive the activations from the keyboard", "the rig"),
    Command("pull", "pull", "copy runs from the daemon's journal to this computer", "the rig"),
    Command("demo", "demo", "simulated daemon + a full treadmill session", "experiments"),
    Command("babble", "treadmill", "babble and train the babble-only map", "experiments"),
    Command("treadmill", "treadmill", "babble, then search for treadmill propulsion",
            "experiments"),
    Command("air", "air", "movements in the air: Task A, Task B, coverage, tracking, strikes",
            "experiments"),
    Command("sweep", "sweep", "many treadmill sessions on simulated rigs", "experiments"),
    Command("reward-survey", "survey", "reward of random features, fixed map", "experiments"),
    Command("track", "track", "= g2p air track", "experiments", listed=False),
    Command("perturb", "perturb", "= g2p air perturb", "experiments", listed=False),
    Command("sessions", "sessions", "list sessions and their headline numbers",
            "sessions and maps"),
    Command("show", "show", "print one session's attempt table", "sessions and maps"),
    Command("report", "report", "figures and an HTML page of a session or sweep",
            "sessions and maps"),
    Command("replay", "replay", "re-run the learner over a recorded session", "sessions and maps"),
    Command("animate", "animate", "a video of one recorded run: the leg, belt travel and "
                                  "activations", "sessions and maps"),
    Command("view", "view", "a page on localhost: a run live from telemetry, or a recorded "
                            "session scrubbed", "sessions and maps"),
    Command("export", "export", "write a session's or a run's logs, or a map, in an open format",
            "sessions and maps"),
    Command("lag-scan", "lag_scan", "measure the activation-to-kinematics lag from a session's "
                                    "attempts", "sessions and maps"),
    Command("train-map", "train_map", "train an inverse map (kinematics → activations) and report "
                                      "its errors", "sessions and maps"),
)


class _GroupedHelp(OneLineParser):
    """The top-level parser: `g2p --help` lists the commands under GROUPS' headings."""

    def format_help(self) -> str:
        formatter = self._get_formatter()
        formatter.add_usage(self.usage, self._actions, self._mutually_exclusive_groups)
        formatter.add_text(self.description)
        for group in GROUPS:
            formatter.start_section(group)
            for c in COMMANDS:
                if c.group == group and c.listed:
                    formatter.add_argument(argparse.Action([], dest=c.name, help=c.help,
                                                           metavar=c.name))
            formatter.end_section()
        formatter.start_section("options")
        formatter.add_arguments(a for a in self._actions
                                if a.option_strings and a.help is not argparse.SUPPRESS)
        formatter.end_section()
        formatter.add_text("`g2p COMMAND --help` for a command's options; `--debug` anywhere "
                           "shows tracebacks.")
        return formatter.format_help()


class Subcommands:
    """The subparsers action as a command module sees it: `add_parser` takes the command's
    help from COMMANDS and adds only the commands being built in full."""

    def __init__(self, action: Any, helps: dict[str, str]) -> None:
        self._action, self._helps = action, helps

    def add_parser(self, name: str, **kwargs: Any) -> argparse.ArgumentParser:
        if "help" in kwargs:
            raise TypeError(f"g2p {name}: its help line belongs in host_learner.cli.COMMANDS")
        return self._action.add_parser(name, help=self._helps[name], **kwargs)


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The `g2p` parser: every subcommand in full, or only `command` in full and the others
    as their help line (so that only `command`'s module is imported)."""
    parser = _GroupedHelp(prog="g2p", description=DESCRIPTION)
    parser.add_argument("--version", action=VersionAction)
    parser.add_argument("--debug", action="store_true", help="show tracebacks instead of one-line errors")
    action = parser.add_subparsers(dest="command", required=True, metavar="COMMAND",
                                   parser_class=OneLineParser)
    chosen = next((c.module for c in COMMANDS if c.name == command), None)
    registered: set[str] = set()
    for entry in COMMANDS:
        if command is not None and entry.module != chosen:
            action.add_parser(entry.name, help=entry.help, add_help=False)
        elif entry.module not in registered:
            registered.add(entry.module)
            module = importlib.import_module(f"host_learner.commands.{entry.module}")
            helps = {c.name: c.help for c in COMMANDS if c.module == entry.module}
            module.register(Subcommands(action, helps))
    return parser


def debug_first(words: list[str]) -> list[str]:
    """`--debug` moved to the front wherever it was given (before any `--`), so that it
    works after the command too (`g2p treadmill … --debug`)."""
    end = words.index("--") if "--" in words else len(words)
    if "--debug" not in words[:end]:
        return words
    return ["--debug", *(w for w in words[:end] if w != "--debug"), *words[end:]]


def command_word(words: Sequence[str]) -> str | None:
    """The subcommand named in `words` (the first word that is not an option), if any."""
    return next((w for w in words if not w.startswith("-")), None)


DESCRIPTION = ("Teach a tendon-driven leg to move (the G2P algorithm): talk to its rig daemon "
               "(g2p-pi), babble, learn the inverse map, search for treadmill propulsion, and "
               "stop the rig. `g2p demo` runs it all against a simulated rig.")

#: Modules of the `host` extra (pyproject.toml): the learner's, not the daemon's.
HOST_EXTRA_MODULES = frozenset({"scipy", "torch", "matplotlib", "sklearn"})


def _terminate(signum: int, frame: FrameType | None) -> None:
    raise Terminated(signum)


def _stdout_closed_by_reader() -> bool:
    """Whether stdout is a pipe whose reader has gone (poll reports an error on its write
    end); if so stdout is pointed at /dev/null so that the final flush stays quiet."""
    try:
        fd = sys.stdout.fileno()
        poller = select.poll()
        poller.register(fd, select.POLLOUT)
        closed = any(events & select.POLLERR for _, events in poller.poll(0))
    except (OSError, ValueError):  # stdout replaced, closed or not a file
        return False
    if closed:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, fd)
        os.close(devnull)
    return closed


def main(argv: Sequence[str] | None = None) -> int:
    """Run one `g2p` command; returns the exit status.

    Ctrl-C exits 130 and SIGTERM 143, after the run in flight (if any) has been aborted
    (`RigClient.run`); a command that can be continued prints the command that does it
    (`args.resume_command`, set once it knows its session).
    """
    words = debug_first(list(sys.argv[1:] if argv is None else argv))
    args = build_parser(command_word(words) or "").parse_args(words)
    from protocol.endpoints import EndpointError  # the command's module has imported both
    from protocol.keys import KeyFileError
    from protocol.memory import keep_freed_memory

    args.argv, args.resume_command = words, None
    keep_freed_memory()  # logs of big runs arrive and decode without page faults
    previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        return int(args.func(args))
    except BrokenPipeError:
        if not _stdout_closed_by_reader():
            raise
        return 128 + signal.SIGPIPE  # `g2p show S | head`: the reader has all it wanted
    except (LearnerError, OSError, EndpointError, KeyFileError) as exc:
        if args.debug:
            raise
        print(f"g2p: error: {exc}", file=sys.stderr)
        return 1
    except ModuleNotFoundError as exc:  # e.g. the Pi's install, which has no learner extra
        if args.debug or exc.name not in HOST_EXTRA_MODULES:
            raise
        print(f"g2p: error: `g2p {args.command}` needs {exc.name}, which comes with the host "
              "extra: pip install 'g2p-rig[host]' (or make setup in a checkout)", file=sys.stderr)
        return 1
    except KeyboardInterrupt as exc:
        signum = exc.signum if isinstance(exc, Terminated) else signal.SIGINT
        name = signal.Signals(signum).name
        if args.resume_command:
            print(f"g2p: stopped by {name}; continue with: {shlex.join(args.resume_command)}",
                  file=sys.stderr)
        else:
            print(f"g2p: stopped by {name}", file=sys.stderr)
        return 128 + signum
    finally:
        signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    raise SystemExit(main())
