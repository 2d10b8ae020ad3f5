"""The daemon's configuration: a TOML file layered under command-line options.

TOML layout (every key optional but the rig's name; each key and its default in
docs/daemon.md, a hardware rig's file in deploy/rig.example.toml):

    [daemon]   bind, telemetry_bind, journal, keys, clock, seed, ...
    [run]      rate_hz, activation_min, ...
    [safety]   hip_deg, knee_deg, max_encoder_failures, ...
    [calibration]  lag_ticks, hip_deg, knee_deg (bring-up's measurements, for the host)
    [rig]      name = "hardware" | "sim" | "fake" | "replay", plus the rig's own keys
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pi_controller.config_tables import build, field_values, read_toml
from pi_controller.errors import ConfigError
from pi_controller.rig_calibration import RigCalibration
from pi_controller.safety import SafetyLimits
from protocol.limits import check_run_fits


@dataclass(frozen=True)
class RunLimits:
    """What a run may ask for."""

    rate_hz: float = 78.0
    """Default loop rate, Hz."""
    min_rate_hz: float = 10.0
    """Lowest rate a run may request, Hz."""
    max_rate_hz: float = 200.0
    """Highest rate a run may request, Hz."""
    activation_min: float = 0.15
    """Clamp floor (idle tension: tendons never go slack)."""
    activation_max: float = 1.0
    """Clamp ceiling."""
    max_run_s: float = 600.0
    """Longest run at the default rate, s (10 minutes)."""
    settle_s: float = 0.0
    """Idle-tension settle before each sequence, s."""
    idle_timeout_s: float = 30.0
    """Outputs go off this long after the last run, s."""
    late_tolerance_ms: float = 2.0
    """A tick starting later than this is flagged late, ms."""

    @property
    def max_ticks(self) -> int:
        return int(self.max_run_s * self.rate_hz)


@dataclass(frozen=True)
class DaemonConfig:
    """Everything `g2p-pi serve` needs."""

    bind: str = "tcp://127.0.0.1:5555"
    """Command ROUTER endpoint."""
    telemetry_bind: str | None = None
    """Telemetry PUB endpoint; None = same host, port + 1 (or a free port)."""
    journal: Path = Path("journal")
    """Journal directory."""
    keys: Path | None = None
    """Daemon key directory (daemon.key_secret + authorized/)."""
    insecure: bool = False
    """Allow a non-loopback bind without CURVE."""
    clock: str = "real"
    """The clock: "real" (wall time) or "virtual" (jumps; a simulated rig only)."""
    ready_file: Path | None = None
    """Where to write the bound endpoints once serving."""
    seed: int = 0
    """Seed of the rig's noise."""
    telemetry_decimation: int = 3
    """Publish every Nth tick (78 Hz / 3 = 26 Hz: a live view at 20 Hz or more)."""
    realtime: bool = True
    """Try SCHED_FIFO and gc-off during runs."""
    cpu: int | None = None
    """Pin the loop process to this CPU."""
    spin_ms: float = 3.0
    """On the real clock the loop sleeps until this long before each deadline, then spins,
    ms. It covers the wake-up delay: a kernel running without preemption (the development
    VM's log says "Dynamic Preempt: none") wakes the loop only when the task on its core
    leaves the kernel, up to about 1.3 ms after the timer under a busy server. Costs
    spin_ms / period of a core (3 ms of a 12.8 ms tick: 23 %)."""
    retention_days: float | None = None
    """Delete fetched runs older than this, days."""
    retention_mb: float | None = None
    """Delete the oldest fetched runs beyond this total size, MB."""
    run: RunLimits = field(default_factory=RunLimits)
    """The [run] table."""
    safety: SafetyLimits = field(default_factory=SafetyLimits)
    """The [safety] table."""
    calibration: RigCalibration = field(default_factory=RigCalibration)
    """The [calibration] table."""
    rig_name: str = "fake"
    """The rig: [rig] name or --rig (load_config refuses to leave it unset)."""
    rig: dict[str, Any] = field(default_factory=dict)
    """The rig's own config table."""
    config_path: Path | None = None
    """The TOML file read (g2p calibrate writes it); None: none."""


MAX_SPIN_MS = 20.0  #: a longer spin than this is a config mistake (a 78 Hz tick is 12.8 ms)

#: DaemonConfig fields that are not keys of the [daemon] table.
_NOT_DAEMON_KEYS = ("run", "safety", "calibration", "rig_name", "rig", "config_path")


def _check_daemon_ranges(daemon: dict[str, Any]) -> None:
    if daemon.get("clock", "real") not in ("real", "virtual"):
        raise ConfigError(f"daemon.clock: must be 'real' or 'virtual', got {daemon['clock']!r}")
    if daemon.get("telemetry_decimation", 1) < 1:
        raise ConfigError(f"daemon.telemetry_decimation: must be ≥ 1, got {daemon['telemetry_decimation']}")
    if not 0 <= daemon.get("spin_ms", 0) <= MAX_SPIN_MS:
        raise ConfigError(f"daemon.spin_ms: must be between 0 and {MAX_SPIN_MS:g}, "
                          f"got {daemon['spin_ms']}")
    for key in ("retention_days", "retention_mb"):
        if (daemon.get(key) or 0) < 0:
            raise ConfigError(f"daemon.{key}: must be ≥ 0, got {daemon[key]}")


def load_config(path: Path | None, overrides: dict[str, Any],
                rig_params: Mapping[str, Any] | None = None) -> DaemonConfig:
    """Read the TOML file (if any), then apply command-line overrides (non-None values) and
    `rig_params` (keys of the `[rig]` table, `--rig-param`; the rig checks them when built)."""
    data = read_toml(path) if path is not None else {}
    unknown = set(data) - {"daemon", "run", "safety", "calibration", "rig"}
    if unknown:
        raise ConfigError(f"{sorted(unknown)[0]}: unknown section")
    daemon = dict(data.get("daemon", {}))
    rig = {**data.get("rig", {}), **(rig_params or {})}
    if "name" in (rig_params or {}):
        raise ConfigError("rig.name: give the rig with --rig, not --rig-param")
    rig_name = rig.pop("name", None)
    for key, value in overrides.items():
        if value is None:
            continue
        if key == "rig":
            rig_name = value
        else:
            daemon[key] = value
    daemon = field_values(DaemonConfig, daemon, "daemon", skip=_NOT_DAEMON_KEYS)
    _check_daemon_ranges(daemon)
    run = build(RunLimits, dict(data.get("run", {})), "run")
    if not 0.0 <= run.activation_min < run.activation_max <= 1.0:
        raise ConfigError("run.activation_min/max: need 0 ≤ min < max ≤ 1")
    if not 0 < run.min_rate_hz <= run.rate_hz <= run.max_rate_hz:
        raise ConfigError("run.rate_hz: need 0 < min_rate_hz ≤ rate_hz ≤ max_rate_hz")
    try:
        check_run_fits(run.max_ticks)
    except ValueError as exc:
        raise ConfigError(f"run.max_run_s: {exc}") from None
    safety = build(SafetyLimits, dict(data.get("safety", {})), "safety")
    calibration = build(RigCalibration, dict(data.get("calibration", {})), "calibration")
    if rig_name is None:  # never a silent fake rig: the command acts on the rig it is told
        where = f"{path} has no [rig] name" if path is not None else "no --config given"
        raise ConfigError(f"no rig named ({where}): give --config FILE whose [rig] names it, "
                          "or --rig NAME (hardware, sim, fake, replay)")
    return DaemonConfig(**daemon, run=run, safety=safety, calibration=calibration,
                        rig_name=rig_name, rig=rig, config_path=path)
