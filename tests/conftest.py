"""Shared fixtures: CURVE keys and a running fake-rig daemon subprocess."""

from __future__ import annotations

import os
import signal
from collections.abc import Iterator
from pathlib import Path

import pytest
from hypothesis import settings

from tests.daemon_proc import DaemonProcess, KeySet, make_keys, start_daemon

# Property tests draw the same examples on every run, so CI never flakes on a new draw;
# HYPOTHESIS_PROFILE=explore searches afresh (that is how the duty-band rounding bug of
# activation_to_duty was found).
settings.register_profile("ci", derandomize=True)
settings.register_profile("explore", derandomize=False)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))

# A shell starts a background job (`make test &`, some CI runners) with SIGINT ignored, and
# an ignored signal stays ignored in every child: the tests that interrupt `g2p` with
# SIGINT would then see it run on. A Python handler is reset to the default on exec, so
# setting one here gives the children the SIGINT a terminal would.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


@pytest.fixture
def keys(tmp_path: Path) -> KeySet:
    return make_keys(tmp_path)


@pytest.fixture
def daemon(tmp_path: Path, keys: KeySet) -> Iterator[DaemonProcess]:
    """A fake-rig daemon on the virtual clock, CURVE on, fresh journal."""
    proc = start_daemon(tmp_path, keys)
    yield proc
    proc.stop()
