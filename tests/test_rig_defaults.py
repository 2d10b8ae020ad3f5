"""A rig's measured lag and joint range (its config's `[calibration]`, advertised in
`hello`) are the experiments' defaults: taken when the option is not given and the
profile does not fix it, recorded in the session; a posture outside the rig's range is
refused before anything is made. Against a real simulated daemon over CURVE."""

from __future__ import annotations

import json
import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest

from host_learner.local_daemon import KeySet, LocalDaemon
from tests.daemon_proc import connection_args, g2p_argv

pytestmark = [pytest.mark.timeout(300), pytest.mark.xdist_group("rig-defaults")]

CALIBRATED = """[rig]
name = "sim"

[calibration]
lag_ticks = 3
hip_deg = [-20.0, 22.0]
knee_deg = [-90.0, 5.0]
"""


@pytest.fixture(scope="module")
def daemon(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LocalDaemon]:
    root = tmp_path_factory.mktemp("rig-defaults")
    (root / "rig.toml").write_text(CALIBRATED)
    with LocalDaemon.start(root / "daemon", KeySet.create(root / "keys"), rig="sim",
                           config=root / "rig.toml") as running:
        yield running


def g2p(daemon: LocalDaemon, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(g2p_argv(*args, *connection_args(daemon)), capture_output=True,
                          text=True, timeout=240)


def recorded_lag(session: Path) -> int:
    return int(json.loads((session / "session.json").read_text())["config"]["lag_ticks"])


def test_hello_advertises_the_calibration(daemon: LocalDaemon) -> None:
    hello = daemon.client().request("hello", {}).body
    assert hello["calibration"] == {"config_file": True, "lag_ticks": 3,
                                    "joint_limits_deg": {"hip": [-20.0, 22.0], "knee": [-90.0, 5.0]}}


@pytest.mark.parametrize("extra,lag", [([], 3), (["--lag-ticks", "1"], 1),
                                       (["--profile", "authors"], 0)],
                         ids=["rig's", "given", "authors-profile"])
def test_babble_takes_the_rigs_lag_unless_told(daemon: LocalDaemon, tmp_path: Path,
                                               extra: list[str], lag: int) -> None:
    session = tmp_path / f"b{lag}"  # the daemon is shared: one run_id per case
    out = g2p(daemon, "babble", "--babble-s", "5", "--seed", "1", "--quiet", "--session",
              str(session), *extra)
    assert out.returncode == 0, out.stderr
    assert recorded_lag(session) == lag


def test_track_refuses_a_posture_outside_the_rigs_range(daemon: LocalDaemon, tmp_path: Path) -> None:
    """The shipped point-to-point trajectory reaches hip 25°, outside the rig's −20..22°:
    refused with one line, no session made."""
    session = tmp_path / "t"
    out = g2p(daemon, "air", "track", "--session", str(session), "--quiet")
    assert out.returncode == 1
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "outside the joint limits" in lines[0], out.stderr
    assert not session.exists()
