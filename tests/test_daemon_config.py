"""The daemon's TOML configuration: layering and every bad value named by its key."""

from __future__ import annotations

from pathlib import Path

import pytest

from pi_controller.config import load_config
from pi_controller.errors import ConfigError


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "daemon.toml"
    path.write_text(text)
    return path


def test_file_values_and_command_line_overrides(tmp_path: Path) -> None:
    path = write(tmp_path, '[daemon]\nseed = 4\njournal = "j"\n[run]\nrate_hz = 100.0\n'
                           '[safety]\nhip_deg = [-10, 10]\n[rig]\nname = "sim"\nscene = "air"\n')
    config = load_config(path, {"seed": 9, "rig": None})
    assert config.seed == 9 and config.journal == Path("j")
    assert config.run.rate_hz == 100.0 and config.run.max_ticks == 60_000
    assert config.safety.hip_deg == (-10.0, 10.0)
    assert config.rig_name == "sim" and config.rig == {"scene": "air"}


@pytest.mark.parametrize(
    ("text", "key"),
    [
        ('[daemon]\nretention_days = "30"\n', "daemon.retention_days"),
        ("[daemon]\ntelemetry_decimation = 0\n", "daemon.telemetry_decimation"),
        ("[daemon]\ninsecure = 1\n", "daemon.insecure"),
        ('[daemon]\nclock = "sundial"\n', "daemon.clock"),
        ("[daemon]\nspin_ms = -1.0\n", "daemon.spin_ms"),
        ("[daemon]\nspin_ms = 50.0\n", "daemon.spin_ms"),
        ("[daemon]\nspin_ms = nan\n", "daemon.spin_ms"),
        ('[daemon]\nspin_ms = "3"\n', "daemon.spin_ms"),
        ("[daemon]\nbogus = 1\n", "daemon.bogus"),
        ("[run]\nrate_hz = 500.0\n", "run.rate_hz"),
        ("[run]\nactivation_min = 0.9\nactivation_max = 0.5\n", "run.activation_min"),
        ("[run]\nmax_run_s = 100000.0\n", "run.max_run_s"),
        ('[safety]\nknee_deg = [10, -10]\n', "safety.knee_deg"),
        ("[safety]\nmax_power_w = true\n", "safety.max_power_w"),
        ("[wobble]\nx = 1\n", "wobble"),
    ],
)
def test_bad_values_name_their_key(tmp_path: Path, text: str, key: str) -> None:
    with pytest.raises(ConfigError) as info:
        load_config(write(tmp_path, text), {})
    assert str(info.value).startswith(key)


def test_missing_and_broken_files(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="does not exist"):
        load_config(tmp_path / "nope.toml", {})
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(write(tmp_path, "[daemon\n"), {})
