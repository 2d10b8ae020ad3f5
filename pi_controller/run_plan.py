"""From a start_run request to a run plan: the one place a run is checked (docs/design.md §4).

`plan_run` turns a decoded start_run body, the daemon's run limits and the rig's
capabilities into a `RunPlan` or raises one `ProtocolError` with the wire code
(docs/protocol.md §4.3 steps 2–4). The envelope schema is checked before it
(`protocol.messages.check_request`); after it, a rig checks only the values of its own
features when it prepares the run (`Rig.begin_run`).

Why this module raises the wire's `ProtocolError`, where the run lifecycle raises its own
refusals (`pi_controller.errors.LifecycleRefusal`): planning is the last step of
validating the request. Its input is the start_run body as decoded from the wire and its
refusals are about that body: the codes are the protocol's and the details name the
body's fields and limits (`option`, `offered`, `choices`, `min_rate_hz`, …, docs/protocol.md
§10.1), as `safety.validate_activations`'s do. The lifecycle (`pi_controller.runs`) takes
only the checked `RunPlan`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pi_controller.config import RunLimits
from pi_controller.feedback import OPTION as FEEDBACK
from pi_controller.feedback import Feedback, parse_feedback
from pi_controller.rig import RigCapabilities
from pi_controller.safety import SafetyLimits, clamp, validate_activations
from protocol.errors import ErrorCode, ProtocolError
from protocol.messages import activations_hash

#: Python types accepted for each feature kind on the wire (docs/protocol.md §8).
_WIRE_KINDS: dict[str, tuple[type, ...]] = {
    "str": (str,), "float": (int, float), "int": (int,), "bool": (bool,), "map": (dict, list),
}


@dataclass
class RunPlan:
    """One checked run: everything the loop and the run lifecycle need.

    Activations are fractions of full drive in [0, 1]; the rate is in Hz. A feedback run
    (`feedback` set) commands the controller's activations instead of `applied`, clamped
    into [idle_tension, activation_max] tick by tick.
    """

    run_id: str
    requested: np.ndarray  #: N×3 float64 as sent by the host
    applied: np.ndarray  #: N×3 after the clamp into the activation band
    clamped: np.ndarray  #: (N,) bool, True where the clamp changed a value
    rate_hz: float
    idle_tension: float  #: activation held outside the sequence (the band's floor)
    settle_ticks: int = 0  #: ticks held at idle tension before the sequence (not read, not logged)
    late_tolerance_ms: float = 2.0  #: a tick starting later than this is flagged late, ms
    activation_max: float = 1.0  #: the band's ceiling
    #: the run options as sent, a feedback option as its `Feedback.record()`
    options: dict[str, Any] = field(default_factory=dict)
    activations_sha256: str = ""  #: `activations_hash(requested)`, the idempotence key
    feedback: Feedback | None = None  #: the controller of a feedback run

    @property
    def n_ticks(self) -> int:
        return len(self.requested)


def rate_range(limits: RunLimits, caps: RigCapabilities) -> tuple[float, float]:
    """The rates a run may ask for, Hz: the daemon's range within the rig's."""
    return max(limits.min_rate_hz, caps.min_rate_hz), min(limits.max_rate_hz, caps.max_rate_hz)


def plan_run(body: Mapping[str, Any], limits: RunLimits, caps: RigCapabilities,
             joints: SafetyLimits) -> RunPlan:
    """Check a start_run body (schema already checked) and plan the run; a feedback run's
    desired angles must lie within the soft limits of `joints`.

    Raises ProtocolError: `bad_activations`/`too_long`, `bad_rate`, `unsupported_feature`
    or `bad_option`, in that order of checking.
    """
    requested = validate_activations(body["activations"], limits.max_ticks)
    rate_hz = float(body.get("rate_hz", limits.rate_hz))
    lo, hi = rate_range(limits, caps)
    if not (math.isfinite(rate_hz) and lo <= rate_hz <= hi):
        raise ProtocolError(ErrorCode.BAD_RATE,
                            f"rate_hz {rate_hz} is outside the allowed {lo}..{hi} Hz",
                            {"min_rate_hz": lo, "max_rate_hz": hi})
    options = check_options(body.get("options", {}), caps)
    feedback = None
    if FEEDBACK in options:
        feedback = parse_feedback(options[FEEDBACK], len(requested), joints)
        options[FEEDBACK] = feedback.record()
    applied, clamped = clamp(requested, limits.activation_min, limits.activation_max)
    return RunPlan(
        run_id=body["run_id"],
        requested=requested,
        applied=applied,
        clamped=clamped,
        rate_hz=rate_hz,
        idle_tension=limits.activation_min,
        settle_ticks=math.floor(limits.settle_s * rate_hz + 0.5),
        late_tolerance_ms=limits.late_tolerance_ms,
        activation_max=limits.activation_max,
        options=options,
        activations_sha256=activations_hash(requested),
        feedback=feedback,
    )


def check_options(options: Mapping[str, Any], caps: RigCapabilities) -> dict[str, Any]:
    """Every option must be an advertised feature, of its kind and among its choices."""
    for name, value in options.items():
        spec = caps.features.get(name)
        if spec is None:
            offered = ", ".join(sorted(caps.features)) or "none"
            raise ProtocolError(
                ErrorCode.UNSUPPORTED_FEATURE,
                f"options.{name}: the {caps.name} rig does not support this feature "
                f"(it offers: {offered})",
                {"option": name, "offered": sorted(caps.features)},
            )
        kinds = _WIRE_KINDS.get(spec.kind, ())
        if (isinstance(value, bool) and spec.kind != "bool") or not isinstance(value, kinds):
            raise ProtocolError(ErrorCode.BAD_OPTION,
                                f"options.{name}: must be {spec.kind}, got {type(value).__name__}",
                                {"option": name})
        if spec.choices and value not in spec.choices:
            raise ProtocolError(ErrorCode.BAD_OPTION,
                                f"options.{name}: {value!r} is not one of {list(spec.choices)}",
                                {"option": name, "choices": list(spec.choices)})
    return dict(options)


def differences(plan: RunPlan, meta: Mapping[str, Any], caps: RigCapabilities) -> list[str]:
    """The fields in which `plan` differs from a journaled run's `meta` (empty: the same run).

    An option given with its default value is the same run as the option left out.
    """
    def with_defaults(options: Mapping[str, Any]) -> dict[str, Any]:
        return {**{n: s.default for n, s in caps.features.items()}, **options}

    return [name for name, same in (
        ("activations", meta["activations_sha256"] == plan.activations_sha256),
        ("options", with_defaults(meta.get("options", {})) == with_defaults(plan.options)),
        ("rate_hz", meta.get("rate_hz") == plan.rate_hz)) if not same]
