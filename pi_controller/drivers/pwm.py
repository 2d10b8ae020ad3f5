"""Motor PWM outputs: activation → duty, and two backends chosen per motor by name.

- "gpiozero": a `PWMOutputDevice` on the pin factory (software-timed on the lgpio
  factory, 1 % duty steps).
- "sysfs": kernel hardware PWM under /sys/class/pwm/pwmchipN/pwmM (2 channels on
  Pi 1–4, 4 on Pi 5, on GPIO 12, 13, 18, 19 with the matching dtoverlay). It keeps
  running if the process dies, which is why systemd runs `g2p-pi safe-off`.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any, Protocol

from gpiozero import PWMOutputDevice
from gpiozero.exc import GPIOZeroError

from pi_controller.errors import ConfigError, DeviceError

#: GPIOs that can carry a kernel hardware PWM channel.
HARDWARE_PWM_PINS = (12, 13, 18, 19)


def activation_to_duty(activation: float, duty_min: float, duty_max: float) -> float:
    """Map an activation in [0, 1] linearly onto the motor's duty band [duty_min, duty_max].

    Raises ValueError for an activation outside [0, 1] (or NaN): the daemon validates
    and clamps before anything reaches a motor, so such a value is a bug upstream.
    """
    if not 0.0 <= activation <= 1.0:
        raise ValueError(f"activation must be in [0, 1], got {activation}")
    duty = duty_min + activation * (duty_max - duty_min)
    return min(max(duty, duty_min), duty_max)  # rounding can land one ulp outside the band


def _check_duty(duty: float) -> None:
    if not 0.0 <= duty <= 1.0:
        raise ValueError(f"duty must be in [0, 1], got {duty}")


class PWMOutput(Protocol):
    """One PWM channel: `set_duty` returns the duty actually written (after quantisation)."""

    frequency_hz: float

    def set_duty(self, duty: float) -> float: ...

    def read_duty(self) -> float: ...

    def close(self) -> None: ...


class GpiozeroPWM:
    """A motor PWM output through gpiozero's `PWMOutputDevice` (active high, starts at duty 0)."""

    def __init__(
        self, pin: int, *, frequency_hz: float, pin_factory: Any = None, name: str = "pwm"
    ) -> None:
        self.name = name
        self.frequency_hz = frequency_hz
        try:
            self._device: PWMOutputDevice | None = PWMOutputDevice(
                pin, frequency=frequency_hz, initial_value=0.0, pin_factory=pin_factory
            )
        except (GPIOZeroError, OSError) as exc:
            raise DeviceError(f"{name}: cannot open PWM on GPIO {pin}: {exc}") from exc

    def set_duty(self, duty: float) -> float:
        """Write `duty` (fraction in [0, 1]); returns the duty the pin then reports."""
        _check_duty(duty)
        self._open_device().value = duty
        return self.read_duty()

    def read_duty(self) -> float:
        """The duty the pin is driven at, fraction."""
        return float(self._open_device().value)

    def close(self) -> None:
        """Drive the pin low and release it. Safe to call twice."""
        if self._device is not None:
            self._device.close()
            self._device = None

    def _open_device(self) -> PWMOutputDevice:
        if self._device is None:
            raise DeviceError(f"{self.name}: PWM output is closed")
        return self._device


class SysfsPWM:
    """A kernel hardware PWM channel driven through sysfs (export, period, duty_cycle, enable).

    `pwmchip` is the chip directory (normally /sys/class/pwm/pwmchipN); a test passes
    a temporary directory laid out the same way. After `export` the kernel creates
    pwmM at once, but udev may take a moment to make its files writable, so opening
    retries for up to `export_timeout_s`.
    """

    def __init__(
        self,
        pwmchip: str | Path,
        channel: int,
        *,
        frequency_hz: float,
        name: str = "pwm",
        export_timeout_s: float = 1.0,
    ) -> None:
        if not frequency_hz > 0:
            raise ValueError(f"frequency must be positive, got {frequency_hz} Hz")
        self.name = name
        self.frequency_hz = frequency_hz
        self._chip = Path(pwmchip)
        self._dir = self._chip / f"pwm{channel}"
        self._channel = channel
        self._period_ns = max(1, round(1e9 / frequency_hz))
        self._open = False
        self._check_chip()
        if not self._dir.is_dir():
            self._write(self._chip / "export", channel)
        self._wait_writable(export_timeout_s)
        self._write(self._dir / "duty_cycle", 0)  # a period below the current duty is refused
        self._write(self._dir / "period", self._period_ns)
        self._write(self._dir / "enable", 1)
        self._open = True

    def set_duty(self, duty: float) -> float:
        """Write `duty` (fraction in [0, 1]); returns the duty after rounding to whole ns."""
        _check_duty(duty)
        if not self._open:
            raise DeviceError(f"{self.name}: PWM output is closed")
        duty_ns = round(duty * self._period_ns)
        self._write(self._dir / "duty_cycle", duty_ns)
        return duty_ns / self._period_ns

    def read_duty(self) -> float:
        """The duty the kernel reports, fraction."""
        return self._read_int("duty_cycle") / self._read_int("period")

    def close(self) -> None:
        """Duty 0, disable, unexport. Safe to call twice."""
        if not self._open:
            return
        self._open = False
        self._write(self._dir / "duty_cycle", 0)
        self._write(self._dir / "enable", 0)
        self._write(self._chip / "unexport", self._channel)

    def _check_chip(self) -> None:
        if not self._chip.is_dir():
            raise DeviceError(
                f"{self.name}: {self._chip} does not exist; enable hardware PWM "
                f"(e.g. dtoverlay=pwm-2chan in /boot/firmware/config.txt)"
            )
        npwm = int((self._chip / "npwm").read_text())
        if self._channel >= npwm:
            raise DeviceError(
                f"{self.name}: {self._chip} has {npwm} channels, no pwm{self._channel}"
            )

    def _wait_writable(self, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                with open(self._dir / "period", "r+"):
                    return
            except (FileNotFoundError, PermissionError) as exc:
                if time.monotonic() >= deadline:
                    raise DeviceError(
                        f"{self.name}: {self._dir} did not become writable within "
                        f"{timeout_s} s after export ({exc.strerror})"
                    ) from exc
                time.sleep(0.01)

    def _write(self, path: Path, value: int) -> None:
        try:
            with open(path, "w") as f:
                f.write(str(value))
        except OSError as exc:
            raise DeviceError(f"{self.name}: cannot write {value} to {path}: {exc.strerror}") from exc

    def _read_int(self, attribute: str) -> int:
        return int((self._dir / attribute).read_text())


#: PWM backend names, as written in a motor's `backend` config key.
BACKENDS = ("gpiozero", "sysfs")


def open_pwm(
    backend: str,
    *,
    pin: int,
    frequency_hz: float,
    pin_factory: Any = None,
    pwmchip: str | Path = "/sys/class/pwm/pwmchip0",
    channel: int | None = None,
    name: str = "pwm",
) -> PWMOutput:
    """Open the PWM backend called `backend` for one motor; an unknown name is a ConfigError.

    gpiozero drives `pin` through `pin_factory`; sysfs drives `channel` of `pwmchip`
    (which the device tree routes to `pin`). Error messages start with `name`.
    """
    if backend == "gpiozero":
        return GpiozeroPWM(pin, frequency_hz=frequency_hz, pin_factory=pin_factory, name=name)
    if backend == "sysfs":
        if channel is None:
            raise ConfigError(f"{name}.channel: the sysfs backend needs a PWM channel")
        return SysfsPWM(pwmchip, channel, frequency_hz=frequency_hz, name=name)
    raise ConfigError(
        f"{name}.backend: unknown PWM backend {backend!r} (known: {', '.join(BACKENDS)})"
    )
