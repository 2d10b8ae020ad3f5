"""Start the real daemon as a subprocess with fresh CURVE keys (for end-to-end tests)."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from host_learner.local_daemon import KeySet, LocalDaemon

DaemonProcess = LocalDaemon


def make_keys(root: Path) -> KeySet:
    """A daemon keypair, a host keypair, and the host in the daemon's allow-list."""
    return KeySet.create(root)


def start_daemon(tmp: Path, keys: KeySet, *, rig: str = "fake", clock: str = "virtual",
                 **kwargs: Any) -> LocalDaemon:
    """`g2p-pi serve` on a free loopback port, the fake rig by default."""
    return LocalDaemon.start(tmp, keys, rig=rig, clock=clock, **kwargs)


@contextmanager
def running_daemon(tmp: Path, keys: KeySet, **kwargs: Any) -> Iterator[LocalDaemon]:
    daemon = start_daemon(tmp, keys, **kwargs)
    try:
        yield daemon
    finally:
        daemon.stop()
