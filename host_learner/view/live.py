"""`--view` of the experiment commands: the view's page served while the experiment runs,
from the daemon's telemetry and the session folder as it grows."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from host_learner.client import RigClient
from host_learner.view.feed import TelemetryFeed
from host_learner.view.server import ViewServer
from protocol.cli_args import number

#: A TCP port, 0 for a free one the system picks.
port_number = number(int, low=0, high=65535)


def add_view_args(parser: argparse.ArgumentParser) -> None:
    """--view and --view-port."""
    parser.add_argument("--view", action="store_true",
                        help="serve a live view of the experiment on 127.0.0.1 while it runs "
                             "(the URL is printed on stderr; docs/view.md)")
    parser.add_argument("--view-port", type=port_number, default=0, metavar="PORT",
                        help="the view's port on 127.0.0.1 (default: a free one)")


@contextmanager
def experiment_view(args: argparse.Namespace, client: RigClient, root: Path) -> Iterator[None]:
    """With --view, the view of the session at `root` (which may not exist yet) and of the
    telemetry of `client`'s daemon, for as long as the block runs; a port in use is a
    LearnerError before the block starts. Without --view, nothing."""
    if not args.view:
        yield
        return
    server = serve(args.view_port, client, root)
    print(f"view: {server.url}", file=sys.stderr, flush=True)
    try:
        yield
    finally:
        server.stop()


def serve(port: int, client: RigClient, root: Path | None) -> ViewServer:
    """The view of `client`'s daemon's telemetry (its endpoint from hello: the one request
    the view makes) and of the session at `root`, serving in its own threads."""
    server = ViewServer(port, None, root)  # the port first: in use, nothing else starts
    try:
        endpoint = client.hello()["telemetry_endpoint"]
    except BaseException:
        server.server_close()
        raise
    server.feed = TelemetryFeed(endpoint, client.keys)
    server.start()
    return server
