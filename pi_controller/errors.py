"""The daemon's exception hierarchy. Each error also inherits the builtin it resembles."""

from __future__ import annotations


class RigError(Exception):
    """Base of every error raised by a rig or a device driver."""


class ConfigError(RigError, ValueError):
    """A rig or daemon configuration is invalid; the message names the config key."""


class UnknownRigError(ConfigError, LookupError):
    """No rig is registered under the requested name."""


class RunRefused(RigError, ValueError):
    """A rig refuses an activation sequence or a run option; `field` names what was refused."""

    def __init__(self, message: str, field: str | None = None) -> None:
        super().__init__(message)
        self.field = field


class DeviceError(RigError, OSError):
    """A device did not answer as its protocol says it must."""


class EncoderTimeout(DeviceError, TimeoutError):
    """An AMT203 did not echo its command within the bounded number of polls."""


class SensorMissing(DeviceError, LookupError):
    """A device is absent from its bus (no ACK at its address)."""


class RigFault(RigError, RuntimeError):
    """A condition that must abort the run (over-current, joint limit, repeated read failures).

    `code` is the stable fault name recorded in the run summary.
    """

    def __init__(self, code: str, message: str) -> None:
        super().__init__(message)
        self.code = code
