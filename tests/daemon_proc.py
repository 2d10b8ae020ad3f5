"""Start the real daemon as a subprocess with fresh CURVE keys (for end-to-end tests)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

from protocol.keys import DAEMON_KEY, HOST_KEY, allow_host, init_keys
from protocol.transport import Client, ClientKeys


@dataclass
class KeySet:
    daemon_dir: Path
    host_dir: Path

    @property
    def daemon_public(self) -> Path:
        return self.daemon_dir / f"{DAEMON_KEY}.key"

    def client_keys(self) -> ClientKeys:
        return ClientKeys.load(self.host_dir, self.daemon_public)


def make_keys(root: Path) -> KeySet:
    """A daemon keypair, a host keypair, and the host in the daemon's allow-list."""
    keys = KeySet(root / "daemon-keys", root / "host-keys")
    init_keys(keys.daemon_dir, DAEMON_KEY)
    init_keys(keys.host_dir, HOST_KEY)
    allow_host(keys.daemon_dir, keys.host_dir / f"{HOST_KEY}.key")
    return keys


@dataclass
class DaemonProcess:
    proc: subprocess.Popen[bytes]
    endpoint: str
    telemetry_endpoint: str
    keys: KeySet
    journal: Path
    stderr_path: Path
    clients: list[Client] = field(default_factory=list)

    def client(self, timeout_s: float = 10.0) -> Client:
        """A CURVE client; closed by `stop()` (a garbage-collected zmq context can block)."""
        client = Client(self.endpoint, self.keys.client_keys(), timeout_s=timeout_s)
        self.clients.append(client)
        return client

    def log_events(self) -> list[dict]:
        """The daemon's structured log lines so far."""
        lines = self.stderr_path.read_text().splitlines()
        return [json.loads(line) for line in lines if line.startswith("{")]

    def signal(self, sig: int) -> None:
        self.proc.send_signal(sig)

    def stop(self, timeout_s: float = 20.0) -> int:
        for client in self.clients:
            client.close()
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        return self.proc.returncode


def start_daemon(tmp: Path, keys: KeySet, *, rig: str = "fake", clock: str = "virtual",
                 journal: Path | None = None, extra: list[str] | None = None,
                 config: Path | None = None, ready_timeout_s: float = 30.0) -> DaemonProcess:
    """Launch `g2p-pi serve` bound to a free loopback port; wait for its ready file."""
    journal = journal or tmp / "journal"
    tag = f"{time.monotonic_ns()}"
    ready = tmp / f"ready-{tag}.json"
    stderr_path = tmp / f"daemon-{tag}.log"
    cmd = [sys.executable, "-m", "pi_controller.cli", "serve", "--rig", rig, "--clock", clock,
           "--bind", "tcp://127.0.0.1:0", "--telemetry-bind", "tcp://127.0.0.1:0",
           "--journal", str(journal), "--keys", str(keys.daemon_dir), "--ready-file", str(ready)]
    if config is not None:
        cmd += ["--config", str(config)]
    cmd += extra or []
    with open(stderr_path, "wb") as err:
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=err,
                                env={**os.environ, "PYTHONUNBUFFERED": "1"})
    deadline = time.monotonic() + ready_timeout_s
    while not ready.exists():
        if proc.poll() is not None:
            raise RuntimeError(f"daemon exited {proc.returncode}: {stderr_path.read_text()}")
        if time.monotonic() > deadline:
            proc.kill()
            raise RuntimeError(f"daemon not ready in {ready_timeout_s} s: {stderr_path.read_text()}")
        time.sleep(0.02)
    info = json.loads(ready.read_text())
    return DaemonProcess(proc, info["endpoint"], info["telemetry_endpoint"], keys, journal,
                         stderr_path)


@contextmanager
def running_daemon(tmp: Path, keys: KeySet, **kwargs: object) -> Iterator[DaemonProcess]:
    daemon = start_daemon(tmp, keys, **kwargs)  # type: ignore[arg-type]
    try:
        yield daemon
    finally:
        daemon.stop()
