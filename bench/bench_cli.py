"""Benchmark: how soon the command lines answer, each a fresh process as a user runs it.

- `g2p --help` and `g2p-pi --help` (floor 0.3 s), beside `python -c pass`, the
  interpreter's own start-up, timed in the same run;
- `g2p status` against a local simulated daemon with CURVE (floor 0.5 s);
- `g2p babble` with a host key the daemon has not authorised: the time to its one-line
  error, and whether torch had been imported by then (floor: it had not; babble connects
  and fails before loading the learner).

Run directly (`python -m bench.bench_cli`) or through the bench runner, which calls `run()`.
"""

from __future__ import annotations

import json
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from bench.common import REPO, row
from host_learner.local_daemon import KeySet, LocalDaemon
from protocol.keys import HOST_KEY, init_keys

BENCH = "cli"
REPEATS = 7
HELP_FLOOR_S = 0.3
STATUS_FLOOR_S = 0.5
#: Runs `host_learner.cli.main` on argv[1:] and prints its exit status and whether torch got
#: imported, as one JSON line on stdout (after whatever the command printed).
PROBE = ("import json, sys\n"
         "from host_learner.cli import main\n"
         "rc = main(sys.argv[1:])\n"
         "print(json.dumps({'rc': rc, 'torch': 'torch' in sys.modules}))\n")


def timed(argv: Sequence[str],
          repeats: int = REPEATS) -> tuple[list[float], subprocess.CompletedProcess[str]]:
    """Wall times (s) of `repeats` runs of `argv` from the repository, and the last run."""
    times, done = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        done = subprocess.run(list(argv), cwd=REPO, capture_output=True, text=True, timeout=120)
        times.append(time.perf_counter() - start)
    assert done is not None
    return times, done


def script(name: str) -> list[str]:
    """The installed console script `name` beside this interpreter."""
    path = Path(sys.executable).parent / name
    if not path.exists():
        raise RuntimeError(f"{path} is not installed (make setup)")
    return [str(path)]


def help_rows() -> list[dict[str, Any]]:
    python, _ = timed([sys.executable, "-c", "pass"])
    rows = [row(BENCH, "python_c_pass", python)]
    for name in ("g2p", "g2p-pi"):
        times, done = timed([*script(name), "--help"])
        if done.returncode != 0:
            raise RuntimeError(f"{name} --help exited {done.returncode}: {done.stderr.strip()}")
        median = statistics.median(times)
        rows.append(row(BENCH, f"{name}_help", times,
                        over_python_start_s=round(median - statistics.median(python), 3),
                        floor_met=median <= HELP_FLOOR_S, floor=f"{name} --help ≤ {HELP_FLOOR_S} s"))
    return rows


def daemon_rows(tmp: Path) -> list[dict[str, Any]]:
    keys = KeySet.create(tmp / "keys")
    stranger = tmp / "stranger-keys"
    init_keys(stranger, HOST_KEY)  # a valid keypair the daemon has never been told about
    with LocalDaemon.start(tmp / "daemon", keys, rig="sim") as daemon:
        connection = ["--pi", daemon.endpoint, "--pi-key", str(keys.daemon_public)]
        status, done = timed([*script("g2p"), "status", *connection, "--keys", str(keys.host_dir)])
        if done.returncode != 0:
            raise RuntimeError(f"g2p status exited {done.returncode}: {done.stderr.strip()}")
        babble, done = timed([sys.executable, "-c", PROBE, "babble", *connection,
                              "--keys", str(stranger), "--session", str(tmp / "never"),
                              "--timeout", "5"], repeats=3)
    outcome = json.loads(done.stdout.strip().splitlines()[-1])
    median = statistics.median(status)
    return [
        row(BENCH, "g2p_status_sim_daemon", status, floor_met=median <= STATUS_FLOOR_S,
            floor=f"g2p status against a local daemon ≤ {STATUS_FLOOR_S} s"),
        row(BENCH, "g2p_babble_refused_key", babble, exit_status=outcome["rc"],
            torch_imported=outcome["torch"], error=done.stderr.strip().splitlines()[-1][:120],
            floor_met=outcome["rc"] != 0 and not outcome["torch"],
            floor="babble fails on an unauthorised key before importing torch"),
    ]


def run() -> list[dict[str, Any]]:
    """Six rows: python start-up, the two --help, status, and babble with a refused key."""
    with tempfile.TemporaryDirectory(prefix="bench-cli-") as name:
        return help_rows() + daemon_rows(Path(name))


if __name__ == "__main__":
    for result in run():
        print(result)
