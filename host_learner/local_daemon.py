"""Start a rig daemon on this machine as a subprocess: for the demo, sweeps and tests.

It binds a free loopback port (`--bind tcp://127.0.0.1:0`), writes a ready file
with its endpoints, and runs with fresh CURVE keys unless given some.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from host_learner.errors import LearnerError
from protocol.keys import DAEMON_KEY, HOST_KEY, allow_host, init_keys
from protocol.transport import Client, ClientKeys


@dataclass(frozen=True)
class KeySet:
    """A daemon key directory with the host's key in its allow-list, and the host's keys."""

    daemon_dir: Path
    host_dir: Path

    @property
    def daemon_public(self) -> Path:
        return self.daemon_dir / f"{DAEMON_KEY}.key"

    def client_keys(self) -> ClientKeys:
        return ClientKeys.load(self.host_dir, self.daemon_public)

    @classmethod
    def create(cls, root: Path) -> KeySet:
        keys = cls(root / "daemon-keys", root / "host-keys")
        init_keys(keys.daemon_dir, DAEMON_KEY)
        init_keys(keys.host_dir, HOST_KEY)
        allow_host(keys.daemon_dir, keys.host_dir / f"{HOST_KEY}.key")
        return keys


@dataclass
class LocalDaemon:
    """A running `g2p-pi serve` subprocess."""

    proc: subprocess.Popen[bytes]
    endpoint: str
    telemetry_endpoint: str
    keys: KeySet | None  #: None: a plain (no CURVE) daemon on loopback
    journal: Path
    stderr_path: Path
    clients: list[Client] = field(default_factory=list)

    @classmethod
    def start(cls, workdir: Path, keys: KeySet | None, *, rig: str = "sim", clock: str = "virtual",
              journal: Path | None = None, config: Path | None = None,
              extra: Sequence[str] = (), launcher: Sequence[str] = (),
              ready_timeout_s: float = 60.0, ready_file: Path | None = None,
              env: Mapping[str, str] | None = None, new_session: bool = False) -> LocalDaemon:
        """Launch the daemon and wait until its ready file (`ready_file`, default one of its
        own in `workdir`) appears. `launcher` prefixes the command (e.g. `nice -n 5`, or
        `setpriv ...` to run it with fewer privileges); `env` replaces this process's
        environment for it; `new_session` keeps the terminal's Ctrl-C from reaching it (its
        owner stops it)."""
        workdir.mkdir(parents=True, exist_ok=True)
        journal = journal or workdir / "journal"
        tag = str(time.monotonic_ns())
        ready = ready_file or workdir / f"ready-{tag}.json"
        ready.unlink(missing_ok=True)  # a stale one, left by a daemon that was killed
        stderr_path = workdir / f"daemon-{tag}.log"
        cmd = [*launcher, sys.executable, "-m", "pi_controller.cli", "serve", "--rig", rig, "--clock", clock,
               "--bind", "tcp://127.0.0.1:0", "--telemetry-bind", "tcp://127.0.0.1:0",
               "--journal", str(journal), "--ready-file", str(ready)]
        if keys is not None:
            cmd += ["--keys", str(keys.daemon_dir)]
        if config is not None:
            cmd += ["--config", str(config)]
        cmd += list(extra)
        with open(stderr_path, "wb") as err:
            proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=err, cwd=workdir,
                                    env={**(os.environ if env is None else env), "PYTHONUNBUFFERED": "1"},
                                    start_new_session=new_session)
        deadline = time.monotonic() + ready_timeout_s
        while not ready.exists():
            if proc.poll() is not None:
                raise LearnerError(f"daemon exited with {proc.returncode}: "
                                   f"{_last_line(stderr_path)}")
            if time.monotonic() > deadline:
                proc.kill()
                raise LearnerError(f"daemon not ready within {ready_timeout_s} s "
                                   f"(log: {stderr_path})")
            time.sleep(0.02)
        info = json.loads(ready.read_text())
        return cls(proc, info["endpoint"], info["telemetry_endpoint"], keys, journal, stderr_path)

    @staticmethod
    def rig_param_args(params: Mapping[str, str]) -> list[str]:
        """`--rig-param KEY=VALUE` arguments of the daemon for `params` (texts, unparsed)."""
        return [arg for key, value in sorted(params.items()) for arg in ("--rig-param", f"{key}={value}")]

    @classmethod
    def check_rig(cls, params: Mapping[str, str], *, rig: str = "sim") -> None:
        """Ask the daemon's own `g2p-pi check` whether `rig` takes `params` (the daemon knows
        each key's type and range; the host does not import it). A refusal is a LearnerError
        with the daemon's one line."""
        cmd = [sys.executable, "-m", "pi_controller.cli", "check", "--rig", rig,
               *cls.rig_param_args(params)]
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
        if done.returncode != 0:
            lines = [line for line in done.stderr.splitlines() if line.strip()]
            why = lines[-1].removeprefix("g2p-pi: error: ") if lines else f"exit {done.returncode}"
            raise LearnerError(f"--rig-param: the {rig} rig refuses it: {why}")

    def client(self, timeout_s: float = 10.0) -> Client:
        """A CURVE client, closed by `stop()` (a garbage-collected zmq context can block)."""
        keys = self.keys.client_keys() if self.keys is not None else None
        client = Client(self.endpoint, keys, timeout_s=timeout_s)
        self.clients.append(client)
        return client

    def log_events(self) -> list[dict]:
        """The daemon's structured log lines so far."""
        lines = self.stderr_path.read_text().splitlines()
        return [json.loads(line) for line in lines if line.startswith("{")]

    def signal(self, sig: int) -> None:
        self.proc.send_signal(sig)

    def stop(self, timeout_s: float = 20.0) -> int:
        """SIGTERM (then SIGKILL after `timeout_s`); returns the exit status. Idempotent."""
        for client in self.clients:
            client.close()
        self.clients.clear()
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        return self.proc.returncode

    def __enter__(self) -> LocalDaemon:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def _last_line(path: Path) -> str:
    lines = [line for line in path.read_text().splitlines() if line.strip()]
    return lines[-1] if lines else "(no output)"
