"""The daemon's configuration: a TOML file layered under command-line options.

TOML layout (every key optional but the rig's name; each key and its default in
docs/daemon.md, a hardware rig's file in deploy/rig.example.toml):

    [daemon]   bind, telemetry_bind, journal, keys, clock, seed, ...
    [run]      rate_hz, activation_min, ...
    [safety]   hip_deg, knee_deg, max_encoder_failures, ...
    [rig]      name = "hardware" | "sim" | "fake", plus the rig's own keys
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from pi_controller.errors import ConfigError
from pi_controller.safety import SafetyLimits
from protocol.limits import check_run_fits


@dataclass(frozen=True)
class RunLimits:
    """What a run may ask for."""

    rate_hz: float = 78.0  #: default loop rate, Hz
    min_rate_hz: float = 10.0  #: lowest rate a run may request, Hz
    max_rate_hz: float = 200.0  #: highest rate a run may request, Hz
    activation_min: float = 0.15  #: clamp floor (idle tension: tendons never go slack)
    activation_max: float = 1.0  #: clamp ceiling
    max_run_s: float = 600.0  #: longest run at the default rate, s (10 minutes)
    settle_s: float = 0.0  #: idle-tension settle before each sequence, s
    idle_timeout_s: float = 30.0  #: outputs go off this long after the last run, s
    late_tolerance_ms: float = 2.0  #: a tick starting later than this is flagged late, ms

    @property
    def max_ticks(self) -> int:
        return int(self.max_run_s * self.rate_hz)


@dataclass(frozen=True)
class DaemonConfig:
    """Everything `g2p-pi serve` needs."""

    bind: str = "tcp://127.0.0.1:5555"  #: command ROUTER endpoint
    telemetry_bind: str | None = None  #: telemetry PUB endpoint; None = same host, port + 1 (or a free port)
    journal: Path = Path("journal")  #: journal directory
    keys: Path | None = None  #: daemon key directory (daemon.key_secret + authorized/)
    insecure: bool = False  #: allow a non-loopback bind without CURVE
    clock: str = "real"  #: "real" or "virtual"
    ready_file: Path | None = None  #: where to write the bound endpoints once serving
    seed: int = 0  #: seed of the rig's noise
    telemetry_decimation: int = 4  #: publish every Nth tick (78 Hz / 4 ≈ 20 Hz)
    realtime: bool = True  #: try SCHED_FIFO and gc-off during runs
    cpu: int | None = None  #: pin the loop process to this CPU
    retention_days: float | None = None  #: delete fetched runs older than this
    retention_mb: float | None = None  #: delete oldest fetched runs beyond this total size
    run: RunLimits = field(default_factory=RunLimits)
    safety: SafetyLimits = field(default_factory=SafetyLimits)
    rig_name: str = "fake"
    rig: dict[str, Any] = field(default_factory=dict)  #: the rig's own config table
    config_path: Path | None = None  #: the TOML file read (g2p calibrate writes it); None: none


def _build(cls: type, table: dict[str, Any], section: str) -> Any:
    known = {f.name: f for f in fields(cls)}
    kwargs: dict[str, Any] = {}
    for key, value in table.items():
        if key not in known:
            raise ConfigError(f"{section}.{key}: unknown key")
        default = getattr(cls(), key)
        if isinstance(default, tuple):
            if not (isinstance(value, list | tuple) and len(value) == 2
                    and all(isinstance(v, int | float) for v in value) and value[0] < value[1]):
                raise ConfigError(f"{section}.{key}: must be [low, high] with low < high")
            value = (float(value[0]), float(value[1]))
        elif isinstance(default, float):
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
                raise ConfigError(f"{section}.{key}: must be a number, got {value!r}")
            value = float(value)
        elif (isinstance(default, int) and not isinstance(default, bool)
              and (isinstance(value, bool) or not isinstance(value, int))):
            raise ConfigError(f"{section}.{key}: must be an integer, got {value!r}")
        kwargs[key] = value
    return cls(**kwargs)


_NUMBER = (int, float)
#: [daemon] keys and the types their values may have (None allowed for optional ones).
_DAEMON_TYPES: dict[str, tuple[type, ...]] = {
    "bind": (str,), "telemetry_bind": (str,), "journal": (Path,), "keys": (Path,),
    "insecure": (bool,), "clock": (str,), "ready_file": (Path,), "seed": (int,),
    "telemetry_decimation": (int,), "realtime": (bool,), "cpu": (int,),
    "retention_days": _NUMBER, "retention_mb": _NUMBER,
}


def _check_daemon_value(key: str, value: Any) -> None:
    types = _DAEMON_TYPES.get(key)
    if types is None:
        raise ConfigError(f"daemon.{key}: unknown key")
    if value is None and getattr(DaemonConfig(), key) is None:
        return
    if (isinstance(value, bool) and bool not in types) or not isinstance(value, types):
        wanted = " or ".join("path" if t is Path else t.__name__ for t in types)
        raise ConfigError(f"daemon.{key}: must be {wanted}, got {value!r}")
    number = float(value) if isinstance(value, int | float) else 0.0
    if key == "telemetry_decimation" and number < 1:
        raise ConfigError(f"daemon.{key}: must be ≥ 1, got {value}")
    if key in ("retention_days", "retention_mb") and number < 0:
        raise ConfigError(f"daemon.{key}: must be ≥ 0, got {value}")


def load_config(path: Path | None, overrides: dict[str, Any]) -> DaemonConfig:
    """Read the TOML file (if any), then apply command-line overrides (non-None values)."""
    data: dict[str, Any] = {}
    if path is not None:
        try:
            data = tomllib.loads(path.read_text())
        except FileNotFoundError:
            raise ConfigError(f"--config: {path} does not exist") from None
        except IsADirectoryError:
            raise ConfigError(f"--config: {path} is a directory; give the TOML file") from None
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"--config: {path} is not valid TOML: {exc}") from None
    unknown = set(data) - {"daemon", "run", "safety", "rig"}
    if unknown:
        raise ConfigError(f"{sorted(unknown)[0]}: unknown section")
    daemon = dict(data.get("daemon", {}))
    rig = dict(data.get("rig", {}))
    rig_name = rig.pop("name", None)
    for key, value in overrides.items():
        if value is None:
            continue
        if key == "rig":
            rig_name = value
        else:
            daemon[key] = value
    for key in ("journal", "keys", "ready_file"):
        if isinstance(daemon.get(key), str):
            daemon[key] = Path(daemon[key])
    for key, value in daemon.items():
        _check_daemon_value(key, value)
    if daemon.get("clock", "real") not in ("real", "virtual"):
        raise ConfigError(f"daemon.clock: must be 'real' or 'virtual', got {daemon['clock']!r}")
    run = _build(RunLimits, dict(data.get("run", {})), "run")
    if not 0.0 <= run.activation_min < run.activation_max <= 1.0:
        raise ConfigError("run.activation_min/max: need 0 ≤ min < max ≤ 1")
    if not 0 < run.min_rate_hz <= run.rate_hz <= run.max_rate_hz:
        raise ConfigError("run.rate_hz: need 0 < min_rate_hz ≤ rate_hz ≤ max_rate_hz")
    try:
        check_run_fits(run.max_ticks)
    except ValueError as exc:
        raise ConfigError(f"run.max_run_s: {exc}") from None
    safety = _build(SafetyLimits, dict(data.get("safety", {})), "safety")
    if rig_name is None:  # never a silent fake rig: the command acts on the rig it is told
        where = f"{path} has no [rig] name" if path is not None else "no --config given"
        raise ConfigError(f"no rig named ({where}): give --config FILE whose [rig] names it, "
                          "or --rig NAME (hardware, sim, fake, replay)")
    return DaemonConfig(**daemon, run=run, safety=safety, rig_name=rig_name, rig=rig,
                        config_path=path)
