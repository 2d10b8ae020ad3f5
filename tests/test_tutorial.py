"""docs/tutorial.md, run: every ```sh block of the page, in order, in one bash, from the
checkout, with HOME a fresh folder. Part 1 talks to the simulated daemon the page starts;
part 2 deploys to a stand-in Pi (tests/standin_pi.py: a real sshd, the systemctl shim,
the fake rig on a virtual clock) — the page's ```sh yours blocks, the values only a lab
knows, replaced in order by the stand-in's. A block that fails names itself."""

from __future__ import annotations

import re
import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.standin_pi import ROOT, StandInPi, free_port, start_standin

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("deploy"), pytest.mark.timeout(1500)]

TUTORIAL = ROOT / "docs" / "tutorial.md"
BLOCK = re.compile(r"^```sh( yours)?\n(.*?)^```$", re.S | re.M)


def blocks() -> list[tuple[bool, str]]:
    """(is it a *yours* block, its text), in the page's order."""
    return [(bool(m[1]), m[2]) for m in BLOCK.finditer(TUTORIAL.read_text())]


def stand_in_values(pi: StandInPi, home: Path) -> list[str]:
    """What a lab would write in each *yours* block, for the stand-in."""
    port = free_port()
    config = f"""[daemon]
bind = "tcp://127.0.0.1:{port}"
telemetry_bind = "tcp://127.0.0.1:{free_port()}"
clock = "virtual"
realtime = false

[run]
idle_timeout_s = 600.0

[rig]
name = "fake"
"""
    (home / "stand-in-rig.toml").write_text(config)
    return ["export PI=root@127.0.0.1\ncp ~/stand-in-rig.toml ~/my-rig.toml\n",
            f"export G2P_PI=tcp://127.0.0.1:{port}\n"]


@pytest.fixture()
def standin(tmp_path: Path) -> Iterator[StandInPi]:
    pi = start_standin(tmp_path / "standin")
    yield pi
    subprocess.run(pi.env()["SYSTEMCTL"].split() + ["stop", "g2p-pi.service"], timeout=60)
    pi.stop()


def test_the_page_has_the_blocks_this_test_replaces() -> None:
    found = blocks()
    assert sum(yours for yours, _ in found) == 2 and len(found) > 10


def test_every_block_of_the_tutorial_runs(standin: StandInPi, tmp_path: Path) -> None:
    home = tmp_path / "home"
    home.mkdir()
    values = iter(stand_in_values(standin, home))
    script = ["set -euo pipefail"]
    for k, (yours, text) in enumerate(blocks(), 1):
        script += [f"echo '### block {k}' >&2", next(values) if yours else text]
    env = {key: value for key, value in standin.env(HOME=str(home), PI_PORT=str(standin.port),
                                                    PREFIX=str(standin.prefix)).items()
           if not key.startswith("G2P_") and key not in ("VIRTUAL_ENV",)}
    before = git_status()
    done = subprocess.run(["bash", "-c", "\n".join(script)], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=1400)
    last = [line for line in done.stderr.splitlines() if line.startswith("### block")][-1:]
    assert done.returncode == 0, f"{last}: {done.stderr[-3000:]}"
    assert (home / "g2p" / "treadmill-1" / "report.html").is_file()
    assert (home / "g2p" / "best-attempt.mp4").stat().st_size > 10_000
    assert (home / "g2p" / "bringup" / "bringup.json").is_file()
    assert (home / "g2p" / "rig-treadmill" / "report.html").is_file()
    pulled = sorted(p.name for p in (home / "g2p" / "rig-treadmill-from-pi").glob("*.csv"))
    own = sorted(p.name for p in (home / "g2p" / "rig-treadmill" / "runs").glob("rig-treadmill-*.csv"))
    assert own and own == pulled  # the session's own runs (its babble is bring-up's)
    assert "lag_ticks = " in (standin.etc / "rig.toml").read_text()
    assert git_status() == before  # everything went under HOME: the checkout is as it was


def git_status() -> str:
    return subprocess.run(["git", "status", "--porcelain"], cwd=ROOT,
                          capture_output=True, text=True, check=True).stdout
