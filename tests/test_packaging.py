"""The dependency direction of docs/design.md §1: the daemon never needs torch, MuJoCo or the host."""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_the_daemon_imports_without_host_or_simulation_packages() -> None:
    code = (
        "import sys\n"
        "import pi_controller.cli, pi_controller.server, pi_controller.rigs.fake\n"
        "import pi_controller.rigs.hardware, pi_controller.rigs.replay, pi_controller.selftest\n"
        "bad = sorted(m for m in sys.modules if m.split('.')[0] in "
        "{'torch', 'mujoco', 'scipy', 'host_learner', 'sim_bridge'})\n"
        "print(','.join(bad))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60,
                         check=True)
    assert out.stdout.strip() == ""


def test_the_pi_extra_pulls_no_torch_or_mujoco() -> None:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    pi = " ".join(project["dependencies"] + project["optional-dependencies"]["pi"]).lower()
    assert "torch" not in pi and "mujoco" not in pi and "scipy" not in pi
    pins = (ROOT / "constraints.txt").read_text().splitlines()
    assert "torch==2.13.0" in pins and any(p.startswith("mujoco==") for p in pins)
