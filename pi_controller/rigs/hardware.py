"""The paper's rig on a Raspberry Pi: two AMT203 joint encoders, the treadmill counter,
three INA219 power sensors and three motor PWM outputs, composed from a `HardwareConfig`.

The gpiozero pin factory and the SMBus object are injected; by default they are
gpiozero's default factory and `smbus2.SMBus(i2c_bus)`, created only in
`from_config`. Over `sim_bridge.devices` fakes everything but the bus is real code.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from contextlib import ExitStack
from typing import Any

import numpy as np
import smbus2
from gpiozero import Device
from gpiozero.exc import BadPinFactory, PinFactoryFallback

from pi_controller.drivers.amt203 import AMT203
from pi_controller.drivers.ina219 import INA219Sensor, PowerReading, PowerSampler, SMBusI2C
from pi_controller.drivers.pwm import PWMOutput, activation_to_duty, open_pwm
from pi_controller.drivers.quadrature import TreadmillCounter
from pi_controller.errors import DeviceError, RigFault
from pi_controller.hardware_config import (
    ENCODERS,
    MOTORS,
    BeltEncoderConfig,
    EncoderConfig,
    HardwareConfig,
    MotorConfig,
    PowerSensorConfig,
    parse_config,
)
from pi_controller.rig import N_MOTORS, Rig, RigCapabilities, Sample
from protocol.columns import (
    FLAG_HIP_INVALID,
    FLAG_KNEE_INVALID,
    FLAG_OVERCURRENT,
    FLAG_POWER_INVALID,
)

ENCODER_FLAGS = {"hip": FLAG_HIP_INVALID, "knee": FLAG_KNEE_INVALID}


def default_pin_factory() -> Any:
    """gpiozero's default pin factory (lgpio on a Pi); a DeviceError where there is none.

    gpiozero warns once per back end it falls back from; off a Pi that is a screen of
    warnings before the one error that matters, so they are silenced and the error says it.
    """
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", PinFactoryFallback)
            Device.ensure_pin_factory()
    except BadPinFactory as exc:
        raise DeviceError("no GPIO pin factory here: this is not a Raspberry Pi with lgpio "
                          f"({exc}): run it on the rig's Pi (off a Pi, `g2p-pi serve --rig sim` serves "
                          "a simulated rig; selftest has nothing to read)") from exc
    return Device.pin_factory


def open_smbus(bus: int) -> Any:
    """`smbus2.SMBus(bus)`; a DeviceError naming the config key if /dev/i2c-N is missing."""
    try:
        return smbus2.SMBus(bus)
    except OSError as exc:
        raise DeviceError(
            f"rig.power.i2c_bus: cannot open /dev/i2c-{bus} ({exc.strerror}); "
            f"enable I2C (dtparam=i2c_arm=on, i2c_arm_baudrate=400000)"
        ) from exc


def open_encoder(name: str, cfg: EncoderConfig, pin_factory: Any) -> AMT203:
    """The AMT203 of joint `name` on its SPI chip select."""
    key = f"rig.encoders.{name}"
    try:
        spi = pin_factory.spi(port=cfg.spi_port, device=cfg.spi_device)
    except Exception as exc:  # gpiozero raises many types (pin in use, no spidev, ...)
        raise DeviceError(f"{key}: cannot open SPI{cfg.spi_port} CE{cfg.spi_device}: {exc}") from exc
    return AMT203(
        spi,
        offset_deg=cfg.offset_deg,
        direction=cfg.direction,
        max_polls=cfg.max_polls,
        byte_gap_s=cfg.byte_gap_us * 1e-6,
        name=key,
    )


def open_treadmill(cfg: BeltEncoderConfig, pin_factory: Any) -> TreadmillCounter:
    """The treadmill's quadrature counter."""
    return TreadmillCounter(
        cfg.pin_a,
        cfg.pin_b,
        ppr=cfg.ppr,
        drum_diameter_mm=cfg.drum_diameter_mm,
        direction=cfg.direction,
        pin_factory=pin_factory,
        name="rig.treadmill",
    )


def open_power_sensor(name: str, cfg: PowerSensorConfig, i2c: SMBusI2C) -> INA219Sensor:
    """The INA219 on motor `name`'s supply."""
    return INA219Sensor(
        i2c,
        cfg.address,
        shunt_ohms=cfg.shunt_ohms,
        max_current_a=cfg.max_current_a,
        name=f"rig.power.{name}",
    )


def open_motor(name: str, cfg: MotorConfig, pin_factory: Any) -> PWMOutput:
    """Motor `name`'s PWM output on its configured backend, at duty 0."""
    return open_pwm(
        cfg.backend,
        pin=cfg.pin,
        frequency_hz=cfg.frequency_hz,
        pin_factory=pin_factory,
        pwmchip=cfg.pwmchip,
        channel=cfg.channel,
        name=f"rig.motors.{name}",
    )


class HardwareRig(Rig):
    """The physical rig. `read` turns device failures into Sample flags:

    - an encoder timeout sets FLAG_HIP_INVALID / FLAG_KNEE_INVALID and repeats the last
      good angle (NaN before the first good read);
    - a power sensor that failed a read since the last tick sets FLAG_POWER_INVALID
      and reports 0 W / 0 J for its motor;
    - a motor whose current went above `rig.power.mN.max_current_a` sets FLAG_OVERCURRENT
      (the daemon decides to abort).
    A dead power-sampling thread raises RigFault("power_sampler").
    """

    def __init__(
        self,
        config: HardwareConfig,
        *,
        encoders: Mapping[str, AMT203],
        treadmill: TreadmillCounter,
        sampler: PowerSampler,
        motors: Mapping[str, PWMOutput],
        resources: ExitStack,
    ) -> None:
        self._config = config
        self._encoders = dict(encoders)
        self._treadmill = treadmill
        self._sampler = sampler
        self._motors = [motors[m] for m in MOTORS]
        self._duty_bands = [(config.motors[m].duty_min, config.motors[m].duty_max) for m in MOTORS]
        self._max_current_a = [config.power.sensors[m].max_current_a for m in MOTORS]
        self._resources = resources
        self._last_deg = {name: float("nan") for name in ENCODERS}
        self._closed = False

    @classmethod
    def from_config(
        cls,
        config: Mapping[str, Any],
        *,
        seed: int = 0,
        pin_factory: Any = None,
        smbus: Any = None,
    ) -> HardwareRig:
        """Validate `config` (the `[rig]` table), open every device, start power sampling.

        `seed` is unused: the hardware has no randomness. `pin_factory` defaults to
        gpiozero's default factory, `smbus` to `smbus2.SMBus(rig.power.i2c_bus)` (then
        closed with the rig). If any device fails to open, those already opened are
        closed again and the error propagates.
        """
        cfg = parse_config(config)
        with ExitStack() as stack:
            if pin_factory is None:
                pin_factory = default_pin_factory()
            owns_bus = smbus is None
            if owns_bus:
                smbus = open_smbus(cfg.power.i2c_bus)
            i2c = SMBusI2C(smbus, owns_bus=owns_bus)
            stack.callback(i2c.close)
            encoders = {}
            for name in ENCODERS:
                encoders[name] = open_encoder(name, cfg.encoders[name], pin_factory)
                stack.callback(encoders[name].close)
            treadmill = open_treadmill(cfg.treadmill, pin_factory)
            stack.callback(treadmill.close)
            sensors = [open_power_sensor(m, cfg.power.sensors[m], i2c) for m in MOTORS]
            motors: dict[str, PWMOutput] = {}
            for name in MOTORS:
                motors[name] = open_motor(name, cfg.motors[name], pin_factory)
                stack.callback(motors[name].close)
            sampler = PowerSampler(sensors, rate_hz=cfg.power.rate_hz, name="rig.power")
            sampler.start()
            stack.callback(sampler.close)  # closed first: it is the last one pushed
            return cls(
                cfg,
                encoders=encoders,
                treadmill=treadmill,
                sampler=sampler,
                motors=motors,
                resources=stack.pop_all(),
            )

    def capabilities(self) -> RigCapabilities:
        """No optional features; the top rate leaves every tick at least two power samples."""
        return RigCapabilities(
            name="hardware",
            config=self._config.to_dict(),
            max_rate_hz=min(RigCapabilities.max_rate_hz, self._config.power.rate_hz / 2),
        )

    def begin_run(
        self, run_id: str, activations: np.ndarray, options: Mapping[str, Any], rate_hz: float
    ) -> None:
        """Zero the treadmill position and start a fresh energy interval."""
        self._treadmill.reset()
        self._take_power()

    def read(self) -> Sample:
        flags = 0
        for name in ENCODERS:
            try:
                self._last_deg[name] = self._encoders[name].read_deg()
            except OSError:  # EncoderTimeout, DeviceError, or the SPI device's own error
                flags |= ENCODER_FLAGS[name]
        treadmill_mm = self._treadmill.position_mm
        power = self._take_power()
        power_w, energy_j = [], []
        for i in range(N_MOTORS):
            if power.ok[i]:
                power_w.append(power.power_w[i])
                energy_j.append(power.energy_j[i])
            else:
                flags |= FLAG_POWER_INVALID
                power_w.append(0.0)
                energy_j.append(0.0)
            if power.peak_current_a[i] > self._max_current_a[i]:
                flags |= FLAG_OVERCURRENT
        return Sample(
            hip_deg=self._last_deg["hip"],
            knee_deg=self._last_deg["knee"],
            treadmill_mm=treadmill_mm,
            power_w=(power_w[0], power_w[1], power_w[2]),
            energy_j=(energy_j[0], energy_j[1], energy_j[2]),
            flags=flags,
        )

    def drive(self, activations: np.ndarray) -> np.ndarray:
        """Write each motor's duty (its calibrated band); returns the duties written."""
        activations = np.asarray(activations, dtype=float)
        if activations.shape != (N_MOTORS,):
            raise ValueError(f"activations must have shape ({N_MOTORS},), got {activations.shape}")
        duties = [
            activation_to_duty(float(a), lo, hi)
            for a, (lo, hi) in zip(activations, self._duty_bands, strict=True)
        ]
        return np.array(
            [motor.set_duty(d) for motor, d in zip(self._motors, duties, strict=True)]
        )

    def idle(self, tension: float) -> None:
        self.drive(np.full(N_MOTORS, tension))

    def off(self) -> None:
        """Duty 0 on every motor, even if one of them fails (the first error is raised)."""
        errors = []
        for motor in self._motors:
            try:
                motor.set_duty(0.0)
            except DeviceError as exc:
                errors.append(exc)
        if errors:
            raise errors[0]

    def end_run(self) -> None:
        """Nothing to release: the devices stay open between runs."""

    def close(self) -> None:
        """Outputs off, then every device released. Safe to call twice."""
        if self._closed:
            return
        self._closed = True
        try:
            self.off()
        finally:
            self._resources.close()

    def _take_power(self) -> PowerReading:
        try:
            return self._sampler.take()
        except DeviceError as exc:
            raise RigFault("power_sampler", str(exc)) from exc
