"""The `replay` rig: serves a recorded journal (docs/journal.md) behind the `Rig` interface.

A run whose activations (as the rig receives them, after the daemon's clamp), rate and
options match a recorded run reads back that run's samples and duties tick for tick,
so every column the rig owns (angles, belt, power, energy, device flags, duties) is the
recording's; the loop's own columns (times, lateness, late/overrun flags) are the
replaying daemon's, and equal the recording's bit for bit when both ran on the virtual
clock. A run that was never recorded is refused, naming what did not match.

Several recorded runs with the same key (a replay of the best attempt, a retried run)
are served in the order they were recorded, those that ran to their end (or to a fault
of the plant) before those cut short (aborted, the daemon died); after the last, the
first again. A recording cut short ends its replay where its rows end, with the fault
it recorded or `recording_ended`.

The recording is only read: the daemon journals its own runs elsewhere
(`replay_daemon_config`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
from collections import defaultdict
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pi_controller.config import DaemonConfig
from pi_controller.errors import ConfigError, RigFault, RunRefused
from pi_controller.journal import stored_dtype
from pi_controller.rig import FeatureSpec, Rig, RigCapabilities, Sample
from pi_controller.safety import clamp
from protocol.columns import (
    DUTY,
    ENERGY,
    FLAG_CLAMPED,
    FLAG_FAULT,
    FLAG_LATE,
    FLAG_OVERRUN,
    POWER,
    as_current_rows,
)
from protocol.messages import activations_hash

log = logging.getLogger("g2p.replay")

#: Flags the loop sets itself; the rest of a recorded row's flags came from the rig.
LOOP_FLAGS = FLAG_CLAMPED | FLAG_LATE | FLAG_OVERRUN | FLAG_FAULT

#: The folder under `--journal DIR` where a replay daemon given only `--journal` keeps its own runs.
OWN_RUNS = "replays"

_KINDS: tuple[tuple[type, str], ...] = (
    (bool, "bool"), (int, "int"), (float, "float"), (str, "str"), (dict, "map"), (list, "map"),
)


@dataclass(frozen=True)
class RecordedRun:
    """One run of the recorded journal, as the replay serves it."""

    run_id: str
    rig: str  #: the rig it was recorded on
    created: float  #: Unix time the recording began, s
    rate_hz: float
    options: dict[str, Any]
    applied: np.ndarray  #: N×3 activations after the recording daemon's clamp
    rows: np.ndarray  #: the recorded rows (ROW_DTYPE), whole records only
    state: str  #: the recorded summary's state ("incomplete" if it has none)
    fault: dict[str, Any] | None  #: the recorded summary's fault

    @property
    def whole(self) -> bool:
        """True if the run went to its last tick or to a fault of the plant."""
        return len(self.rows) == len(self.applied) or bool(
            len(self.rows) and self.rows["flags"][-1] & FLAG_FAULT)

    def key(self) -> tuple[str, float, str]:
        return run_key(self.applied, self.rate_hz, self.options)


def run_key(applied: np.ndarray, rate_hz: float, options: Mapping[str, Any]) -> tuple[str, float, str]:
    """What a request must match to be served a recording: activations hash, rate, options."""
    return activations_hash(applied), float(rate_hz), json.dumps(dict(options), sort_keys=True)


def load_recording(root: Path) -> list[RecordedRun]:
    """Every run of the journal at `root`, oldest first; ConfigError (naming `rig.journal`
    and the run) for a folder that is not a journal or a run whose activations do not
    hash to its `activations_sha256`."""
    runs_dir = root / "runs"
    if not runs_dir.is_dir():
        raise ConfigError(f"rig.journal: {root} is not a journal (it has no runs/ folder); name the "
                          "recording to replay with --journal DIR or --replay-journal DIR")
    runs = []
    for folder in sorted(runs_dir.iterdir()):
        if not (folder / "meta.json").is_file():
            log.warning("replay journal: %s has no meta.json; ignored", folder)
            continue
        runs.append(_load_run(folder))
    if not runs:
        raise ConfigError(f"rig.journal: {root} holds no recorded run")
    return sorted(runs, key=lambda r: r.created)


def _load_run(folder: Path) -> RecordedRun:
    where = f"rig.journal: run {folder.name!r} ({folder})"
    try:
        meta = json.loads((folder / "meta.json").read_text())
        requested = np.load(folder / "activations.npy", allow_pickle=False)
        raw = (folder / "rows.bin").read_bytes() if (folder / "rows.bin").exists() else b""
        summary_path = folder / "summary.json"
        summary = json.loads(summary_path.read_text()) if summary_path.is_file() else None
    except (OSError, ValueError) as exc:
        raise ConfigError(f"{where}: cannot be read ({exc})") from None
    key = "activations_sha256"
    try:
        digest = str(meta[key])
        key = "activation_band"
        low, high = (float(v) for v in meta[key])
        key = "rate_hz"
        rate_hz = float(meta[key])
        key = "created"
        created = float(meta[key])
    except (KeyError, TypeError, ValueError):
        raise ConfigError(f"{where}: meta.json lacks a valid {key!r}") from None
    if activations_hash(requested) != digest:
        raise ConfigError(f"{where}: its activations.npy does not hash to the activations_sha256 "
                          "of its meta.json; the recording is refused")
    try:
        dtype = stored_dtype(meta)
    except (KeyError, TypeError, ValueError):
        raise ConfigError(f"{where}: meta.json lacks a valid 'row_dtype'") from None
    whole = len(raw) - len(raw) % dtype.itemsize  # a crash may leave part of a record
    rows = as_current_rows(np.frombuffer(raw[:whole], dtype=dtype).copy())
    applied, _ = clamp(requested, low, high)
    state = "incomplete" if summary is None else str(summary.get("state"))
    fault = None if summary is None else summary.get("fault")
    return RecordedRun(folder.name, str(meta.get("rig", "unknown")), created, rate_hz,
                       dict(meta.get("options") or {}), applied, rows[: len(applied)], state, fault)


def recorded_features(runs: list[RecordedRun], rigs: str) -> dict[str, FeatureSpec]:
    """A feature for every option the recorded runs used, its kind from the values seen."""
    seen: dict[str, list[Any]] = defaultdict(list)
    for run in runs:
        for name, value in run.options.items():
            if value not in seen[name]:
                seen[name].append(value)
    features = {}
    for name, values in sorted(seen.items()):
        kind = next((k for t, k in _KINDS if isinstance(values[0], t)), "map")
        choices = tuple(sorted(values)) if kind == "str" else ()
        features[name] = FeatureSpec(kind, f"as recorded on the {rigs} rig: only the recorded "
                                     f"values are served ({len(values)} seen)", choices)
    return features


class ReplayRig(Rig):
    """A recorded journal behind the Rig interface; see the module docstring."""

    def __init__(self, root: Path, runs: list[RecordedRun]) -> None:
        self.root = root
        self._runs = runs
        self._by_key: dict[tuple[str, float, str], list[RecordedRun]] = defaultdict(list)
        for run in sorted(runs, key=lambda r: (not r.whole, r.created)):
            self._by_key[run.key()].append(run)
        self._served: dict[tuple[str, float, str], int] = defaultdict(int)
        rig_names = sorted({r.rig for r in runs})
        self._caps = RigCapabilities(
            name="replay",
            config={"recording_sha256": _recording_digest(runs), "runs": len(runs),
                    "recorded_rigs": rig_names},
            features=recorded_features(runs, "/".join(rig_names)),
        )
        self._run: RecordedRun | None = None
        self._tick = 0
        self._row: np.void | None = None

    @classmethod
    def from_config(cls, config: Mapping[str, Any], *, seed: int = 0) -> ReplayRig:
        """`[rig] journal` is the recorded journal (required); `seed` is unused (a recording
        has its noise in it)."""
        config = dict(config)
        journal = config.pop("journal", None)
        if config:
            raise ConfigError(f"rig.{sorted(config)[0]}: unknown replay rig key (it takes only journal)")
        if not isinstance(journal, str | Path):
            raise ConfigError("rig.journal: the replay rig needs the recorded journal's directory "
                              "(--replay-journal DIR, or [rig] journal = \"DIR\")")
        root = Path(journal)
        return cls(root, load_recording(root))

    # -- Rig interface -----------------------------------------------------------------

    def capabilities(self) -> RigCapabilities:
        return self._caps

    def begin_run(
        self, run_id: str, activations: np.ndarray, options: Mapping[str, Any], rate_hz: float
    ) -> None:
        key = run_key(activations, rate_hz, options)
        candidates = self._by_key.get(key)
        if not candidates:
            raise RunRefused(self._not_recorded(key, len(activations)), field="activations")
        self._run = candidates[self._served[key] % len(candidates)]
        self._served[key] += 1
        self._tick = 0
        self._row = None
        log.info("run %s replays recorded run %s", run_id, self._run.run_id)

    def read(self) -> Sample:
        run = self._require_run()
        if self._tick >= len(run.rows):
            fault = run.fault or {}
            code = str(fault.get("code") or "recording_ended")
            raise RigFault(code, f"the recording of run {run.run_id} ends at tick {self._tick} "
                                 f"({run.state}: {fault.get('message') or 'no fault recorded'})")
        row = run.rows[self._tick]
        self._row = row
        self._tick += 1
        return Sample(
            hip_deg=float(row["hip_deg"]),
            knee_deg=float(row["knee_deg"]),
            treadmill_mm=float(row["treadmill_mm"]),
            power_w=tuple(float(row[p]) for p in POWER),  # type: ignore[arg-type]
            energy_j=tuple(float(row[e]) for e in ENERGY),  # type: ignore[arg-type]
            flags=int(row["flags"]) & ~LOOP_FLAGS,
        )

    def drive(self, activations: np.ndarray) -> np.ndarray:
        run = self._require_run()
        if self._row is None:
            raise RigFault("internal", "drive before read in a replayed run")
        if int(self._row["flags"]) & FLAG_FAULT:
            fault = run.fault or {}
            raise RigFault(str(fault.get("code") or "replayed_fault"),
                           str(fault.get("message") or f"recorded fault of run {run.run_id}"))
        return np.array([float(self._row[d]) for d in DUTY])

    def idle(self, tension: float) -> None:
        """Nothing to hold: a recording has no motors."""

    def off(self) -> None:
        """Nothing to switch off: a recording has no motors."""

    def end_run(self) -> None:
        self._run = None
        self._row = None

    def close(self) -> None:
        """Nothing to release: the recording was read whole at start-up."""

    # -- helpers -----------------------------------------------------------------------

    def _require_run(self) -> RecordedRun:
        if self._run is None:
            raise RigFault("internal", "no replayed run in progress")
        return self._run

    def _not_recorded(self, key: tuple[str, float, str], n_ticks: int) -> str:
        digest, rate_hz, options = key
        same = [r for r in self._runs if activations_hash(r.applied) == digest]
        near = ""
        if same:
            near = (f"; run {same[0].run_id} has these activations at {same[0].rate_hz} Hz with "
                    f"options {json.dumps(same[0].options, sort_keys=True)}")
        return (f"activations: the replay journal {self.root} has no run of these {n_ticks} ticks "
                f"(sha256 {digest[:12]}…, after the clamp) at {rate_hz} Hz with options "
                f"{options}{near}; a replay rig serves only recorded runs")


def _recording_digest(runs: list[RecordedRun]) -> str:
    """sha256 over the recorded runs' ids, activations and rows: a replay's rig config hash."""
    digest = hashlib.sha256()
    for run in runs:
        digest.update(run.run_id.encode())
        digest.update(activations_hash(run.applied).encode())
        digest.update(run.rows.tobytes())
    return digest.hexdigest()


def replay_daemon_config(config: DaemonConfig, replay_journal: Path | None) -> DaemonConfig:
    """Where a replay daemon reads its recording and writes its own runs.

    `--replay-journal DIR` (or `[rig] journal`) names the recording and `--journal` the
    daemon's own journal, as for any rig. Given neither, `--journal DIR` names the
    recording and the daemon journals its own runs in `DIR/replays/`. The two are never
    the same directory. `--replay-journal` with another rig is a ConfigError.
    """
    if config.rig_name != "replay":
        if replay_journal is not None:
            raise ConfigError(f"--replay-journal: only the replay rig reads a recording "
                              f"(this daemon serves the {config.rig_name} rig)")
        return config
    rig = dict(config.rig)
    journal = config.journal
    if replay_journal is not None:
        rig["journal"] = str(replay_journal)
    elif "journal" not in rig:
        rig["journal"] = str(config.journal)
        journal = config.journal / OWN_RUNS
    if Path(rig["journal"]).resolve() == journal.resolve():
        raise ConfigError(f"--journal: {journal} is the recording the replay rig reads; the "
                          "daemon's own runs must go elsewhere")
    return dataclasses.replace(config, rig=rig, journal=journal)
