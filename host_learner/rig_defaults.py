"""A rig's own measurements as the experiments' defaults.

`g2p bringup` (and `g2p calibrate`) write the rig's pairing lag and the joint range its
leg reached into the daemon's config; the daemon advertises them in `hello` under
`calibration` (docs/protocol.md §4.2). An experiment takes them when its option was not
given and its profile does not fix the value (the authors' profile pairs in the same
row, whatever the rig); otherwise, and on a rig never brought up, it keeps the host's
defaults, which are the simulated rig's. What a session used is recorded in its settings
like any other value.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any, TypeVar

T = TypeVar("T")

JointLimits = tuple[tuple[float, float], tuple[float, float]]


def rig_lag_ticks(hello: dict[str, Any]) -> int | None:
    """The lag the rig's bring-up measured, ticks, or None if it never was."""
    lag = (hello.get("calibration") or {}).get("lag_ticks")
    return None if lag is None else int(lag)


def rig_joint_limits(hello: dict[str, Any]) -> JointLimits | None:
    """((hip low, high), (knee low, high)) the rig's calibration reached, degrees, or None."""
    limits = (hello.get("calibration") or {}).get("joint_limits_deg")
    if limits is None:
        return None
    (h0, h1), (k0, k1) = limits["hip"], limits["knee"]
    return (float(h0), float(h1)), (float(k0), float(k1))


def with_rig_lag(config: T, hello: dict[str, Any], *, given: bool, profile: str) -> T:
    """`config` (a settings dataclass with `lag_ticks`) with the rig's measured lag, unless
    the lag was given on the command line or a profile other than the default sets it."""
    lag = rig_lag_ticks(hello)
    if given or profile != "default" or lag is None:
        return config
    return replace(config, lag_ticks=lag)  # type: ignore[type-var]


def with_rig_limits(settings: T, hello: dict[str, Any], *, given: bool) -> T:
    """`settings` (with `joint_limits_deg`) with the rig's calibrated range, unless
    --joint-limits was given."""
    limits = rig_joint_limits(hello)
    if given or limits is None or not hasattr(settings, "joint_limits_deg"):
        return settings
    return replace(settings, joint_limits_deg=limits)  # type: ignore[type-var]
