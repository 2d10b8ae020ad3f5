"""`g2p`: the researcher's command line. Each subcommand lives in host_learner/commands/.

Errors the learner raises on purpose (`LearnerError`) become one line on stderr,
`g2p: error: <message>`, and exit status 1; `--debug` re-raises them with a traceback.
"""

from __future__ import annotations

import argparse
import shlex
import signal
import sys
from collections.abc import Sequence
from types import FrameType

from host_learner.commands import (
    air,
    calibrate,
    demo,
    export,
    jog,
    keys,
    lag_scan,
    monitor,
    perturb,
    replay,
    report,
    sessions,
    show,
    status,
    stop,
    survey,
    sweep,
    track,
    train_map,
    treadmill,
)
from host_learner.errors import LearnerError, Terminated
from protocol.cli_args import OneLineParser, version_line
from protocol.endpoints import EndpointError
from protocol.keys import KeyFileError


def build_parser() -> argparse.ArgumentParser:
    """The `g2p` parser with every subcommand registered."""
    parser = OneLineParser(prog="g2p", description=DESCRIPTION)
    parser.add_argument("--version", action="version", version=version_line("g2p"))
    parser.add_argument("--debug", action="store_true", help="show tracebacks instead of one-line errors")
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    # the order of `g2p --help`: the rig, experiments, analysis, bring-up
    for command in (keys, status, stop, monitor, demo, treadmill, sweep, air, track, perturb,
                    survey, sessions, show, report, replay, export, train_map, lag_scan, calibrate,
                    jog):
        command.register(subparsers)
    return parser


DESCRIPTION = ("Teach a tendon-driven leg to move (the G2P algorithm): talk to its rig daemon "
               "(g2p-pi), babble, learn the inverse map, search for treadmill propulsion, and "
               "stop the rig. `g2p demo` runs it all against a simulated rig.")

#: Modules of the `host` extra (pyproject.toml): the learner's, not the daemon's.
HOST_EXTRA_MODULES = frozenset({"scipy", "torch", "matplotlib", "sklearn"})


def _terminate(signum: int, frame: FrameType | None) -> None:
    raise Terminated(signum)


def main(argv: Sequence[str] | None = None) -> int:
    """Run one `g2p` command; returns the exit status.

    Ctrl-C exits 130 and SIGTERM 143, after the run in flight (if any) has been aborted
    (`RigClient.run`); a command that can be continued prints the command that does it
    (`args.resume_command`, set once it knows its session).
    """
    words = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(words)
    args.argv, args.resume_command = words, None
    previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        return int(args.func(args))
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
