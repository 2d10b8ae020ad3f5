"""`g2p view`: a page on this machine's loopback address showing a run as it happens, or a
recorded session to scrub through (docs/view.md).

    g2p view --pi EP                 the daemon's telemetry, live
    g2p view SESSION                 a recorded session: its attempts, each run scrubbed
    g2p view SESSION --pi EP         both: the telemetry and the session as it grows

It prints the page's URL and serves until Ctrl-C (or --duration-s). It asks the daemon for
its telemetry endpoint (hello) and then only listens: it never sends a command.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

from host_learner.commands.rig_args import add_rig_args, connect
from host_learner.view.live import port_number, serve
from host_learner.view.server import ViewServer
from host_learner.view.session_data import open_recorded
from protocol.cli_args import positive_float


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser("view", description=__doc__,
                                   formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("session", type=Path, nargs="?", metavar="SESSION",
                        help="a session folder (recorded, or one an experiment is writing with "
                             "--pi)")
    add_rig_args(parser)
    parser.add_argument("--port", type=port_number, default=0,
                        help="the page's port on 127.0.0.1 (default: a free one)")
    parser.add_argument("--duration-s", "--duration", dest="duration", type=positive_float,
                        help="stop after this many seconds")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Serve the page; live when no SESSION is given or --pi is."""
    root: Path | None = args.session
    if root is not None:  # not a session (or, recorded, one without runs): one line
        open_recorded(root, need_runs=args.pi is None)
    if root is not None and args.pi is None:
        server = ViewServer(args.port, None, root)
        server.start()
        return wait(server, args.duration)
    with connect(args, retries=0) as client:
        return wait(serve(args.port, client, root), args.duration)


def wait(server: ViewServer, duration: float | None) -> int:
    """Print the URL, then serve until Ctrl-C or `duration` s; stop the server."""
    print(f"view: {server.url} (Ctrl-C to stop)", flush=True)
    end = None if duration is None else time.monotonic() + duration
    try:
        while end is None or time.monotonic() < end:
            time.sleep(0.2 if end is None else max(0.0, min(0.2, end - time.monotonic())))
    except KeyboardInterrupt:
        pass
    finally:
        server.stop()
    return 0
