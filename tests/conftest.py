"""Shared fixtures: CURVE keys and a running fake-rig daemon subprocess."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.daemon_proc import DaemonProcess, KeySet, make_keys, start_daemon


@pytest.fixture
def keys(tmp_path: Path) -> KeySet:
    return make_keys(tmp_path)


@pytest.fixture
def daemon(tmp_path: Path, keys: KeySet) -> Iterator[DaemonProcess]:
    """A fake-rig daemon on the virtual clock, CURVE on, fresh journal."""
    proc = start_daemon(tmp_path, keys)
    yield proc
    proc.stop()
