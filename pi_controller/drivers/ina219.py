"""INA219 power sensors: an smbus2 → busio.I2C adapter, a calibrated sensor, a sampling thread.

adafruit-circuitpython-ina219 talks to any object with the busio.I2C methods;
`SMBusI2C` provides them over an `smbus2.SMBus` (or `sim_bridge.devices.ina219.
FakeSMBus`, which holds the chip's register map). `INA219Sensor` calibrates each
chip from its shunt and the motor's current limit, following the datasheet's
programming procedure. `PowerSampler` reads every sensor in its own thread
and integrates energy between the loop's `take()` calls.

adafruit_register keeps one module-wide scratch buffer, so all INA219 traffic
must come from one thread: while a `PowerSampler` runs, only it reads the sensors.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple, Protocol

import adafruit_ina219
from smbus2 import i2c_msg

from pi_controller.errors import DeviceError, SensorMissing

#: Full-scale shunt voltage of each PGA setting, V; the index is the config register's PG field.
PGA_RANGES_V = (0.04, 0.08, 0.16, 0.32)
CURRENT_FULL_SCALE_COUNTS = 32768  #: the current register is signed 16 bit
CALIBRATION_SCALE = 0.04096  #: datasheet: Cal = trunc(0.04096 / (Current_LSB × R_shunt))
MIN_SLEEP_S = 1e-4  #: the sampling thread always sleeps at least this long between rounds


class SMBusLike(Protocol):
    """The calls `SMBusI2C` makes on an `smbus2.SMBus`."""

    def i2c_rdwr(self, *i2c_msgs: i2c_msg) -> None: ...

    def write_quick(self, i2c_addr: int, force: bool | None = None) -> None: ...

    def close(self) -> None: ...


class SMBusI2C:
    """The busio.I2C methods (try_lock, unlock, writeto, readfrom_into,
    writeto_then_readfrom, scan) over an smbus2 bus, with real I2C messages.

    An empty write (the library's probe) is an SMBus quick command. `close` closes
    the underlying bus only when `owns_bus` is true.
    """

    def __init__(self, bus: SMBusLike, *, owns_bus: bool = False) -> None:
        self._bus = bus
        self._owns_bus = owns_bus
        self._lock = threading.Lock()
        self._closed = False

    def try_lock(self) -> bool:
        """Take the bus if it is free; never blocks."""
        return self._lock.acquire(blocking=False)

    def unlock(self) -> None:
        """Release the bus taken by `try_lock`."""
        self._lock.release()

    def writeto(
        self, address: int, buffer: bytes | bytearray, *, start: int = 0, end: int | None = None
    ) -> None:
        """Write `buffer[start:end]` to `address` in one message (quick command if empty)."""
        data = bytes(buffer[start:end])
        if data:
            self._bus.i2c_rdwr(i2c_msg.write(address, data))
        else:
            self._bus.write_quick(address)

    def readfrom_into(
        self, address: int, buffer: bytearray, *, start: int = 0, end: int | None = None
    ) -> None:
        """Read `end - start` bytes from `address` into `buffer[start:end]`."""
        end = len(buffer) if end is None else end
        read = i2c_msg.read(address, end - start)
        self._bus.i2c_rdwr(read)
        buffer[start:end] = bytes(read)

    def writeto_then_readfrom(
        self,
        address: int,
        buffer_out: bytes | bytearray,
        buffer_in: bytearray,
        *,
        out_start: int = 0,
        out_end: int | None = None,
        in_start: int = 0,
        in_end: int | None = None,
    ) -> None:
        """Write then read with a repeated start (one combined transaction)."""
        in_end = len(buffer_in) if in_end is None else in_end
        write = i2c_msg.write(address, bytes(buffer_out[out_start:out_end]))
        read = i2c_msg.read(address, in_end - in_start)
        self._bus.i2c_rdwr(write, read)
        buffer_in[in_start:in_end] = bytes(read)

    def scan(self) -> list[int]:
        """The 7-bit addresses in 0x08..0x77 that acknowledge a quick command."""
        found = []
        for address in range(0x08, 0x78):
            try:
                self._bus.write_quick(address)
            except OSError:
                continue
            found.append(address)
        return found

    def close(self) -> None:
        """Close the bus if this adapter owns it. Safe to call twice."""
        if not self._closed and self._owns_bus:
            self._bus.close()
        self._closed = True

    deinit = close  # busio's name


class INA219Reading(NamedTuple):
    """One reading of a sensor."""

    current_a: float
    power_w: float


class INA219Sensor:
    """One INA219, calibrated so that its range just covers `max_current_a` at the widest
    resolution: the smallest PGA range above max_current_a × shunt_ohms, and
    Current_LSB = that range's full-scale current / 32768.
    """

    def __init__(
        self,
        i2c: Any,
        address: int,
        *,
        shunt_ohms: float = 0.1,
        max_current_a: float = 2.0,
        name: str = "ina219",
    ) -> None:
        self.name = name
        self.address = address
        shunt_v = max_current_a * shunt_ohms
        gain = next((g for g, v in enumerate(PGA_RANGES_V) if v > shunt_v), None)
        if gain is None:
            raise ValueError(
                f"{max_current_a} A × {shunt_ohms} Ω exceeds the INA219's {PGA_RANGES_V[-1]} V"
            )
        full_scale_a = PGA_RANGES_V[gain] / shunt_ohms
        ideal_lsb_a = full_scale_a / CURRENT_FULL_SCALE_COUNTS
        #: calibration register value (its bit 0 does not exist on the chip)
        self.calibration = int(CALIBRATION_SCALE / (ideal_lsb_a * shunt_ohms)) & 0xFFFE
        #: current per count of the current register, A
        self.current_lsb_a = CALIBRATION_SCALE / (self.calibration * shunt_ohms)
        #: power per count of the power register, W (datasheet: 20 × Current_LSB)
        self.power_lsb_w = 20 * self.current_lsb_a
        try:
            self._chip = adafruit_ina219.INA219(i2c, address)
            self._chip.gain = gain
            self._chip.calibration = self.calibration
        except ValueError as exc:  # the library's probe: "No I2C device at address"
            raise SensorMissing(f"{name}: no INA219 answers at I2C address 0x{address:02X}") from exc
        except OSError as exc:
            raise DeviceError(f"{name}: INA219 at 0x{address:02X}: {exc}") from exc

    def read(self) -> INA219Reading:
        """Current (A) and power (W) from the chip's current and power registers."""
        try:
            # Rewrite calibration first, as the library does: a brown-out resets it to 0.
            self._chip.calibration = self.calibration
            return INA219Reading(
                current_a=self._chip.raw_current * self.current_lsb_a,
                power_w=self._chip.raw_power * self.power_lsb_w,
            )
        except OSError as exc:
            raise DeviceError(f"{self.name}: INA219 at 0x{self.address:02X}: {exc}") from exc

    def bus_voltage_v(self) -> float:
        """Load-side bus voltage, V."""
        try:
            return float(self._chip.bus_voltage)
        except OSError as exc:
            raise DeviceError(f"{self.name}: INA219 at 0x{self.address:02X}: {exc}") from exc


class PowerSensor(Protocol):
    """What `PowerSampler` reads."""

    name: str

    def read(self) -> INA219Reading: ...


@dataclass(frozen=True)
class PowerReading:
    """What the sampler gathered since the previous `take`, one entry per sensor."""

    power_w: tuple[float, ...]
    """Mean power over the interval, W (the last sample's if no interval was covered)."""
    energy_j: tuple[float, ...]
    """Energy over the interval, J (trapezoidal between successive samples)."""
    peak_current_a: tuple[float, ...]
    """Largest |current| sampled in the interval, A."""
    ok: tuple[bool, ...]
    """False if a read of that sensor failed in the interval."""
    rounds: int
    """Sampling rounds (one read of every sensor) in the interval."""


class _Integrator:
    """Energy bookkeeping of one sensor: each segment between two good samples is counted
    once, in the interval of its later sample; a failed read breaks the chain."""

    def __init__(self) -> None:
        self.last_t: float | None = None
        self.last_power_w = 0.0
        self.energy_j = 0.0
        self.duration_s = 0.0
        self.peak_current_a = 0.0
        self.failed = False

    def add(self, t: float, reading: INA219Reading) -> None:
        if self.last_t is not None:
            dt = t - self.last_t
            self.energy_j += 0.5 * (reading.power_w + self.last_power_w) * dt
            self.duration_s += dt
        self.last_t = t
        self.last_power_w = reading.power_w
        self.peak_current_a = max(self.peak_current_a, abs(reading.current_a))

    def fail(self) -> None:
        self.failed = True
        self.last_t = None

    def take(self) -> tuple[float, float, float, bool]:
        power_w = self.energy_j / self.duration_s if self.duration_s > 0 else self.last_power_w
        result = (power_w, self.energy_j, self.peak_current_a, not self.failed)
        self.energy_j = self.duration_s = self.peak_current_a = 0.0
        self.failed = False
        return result


class PowerSampler:
    """Reads every sensor `rate_hz` times a second in a daemon thread and integrates energy.

    The thread keeps an absolute grid of deadlines (a late round does not bunch the
    next ones) and always sleeps at least `MIN_SLEEP_S` between rounds, so it
    never keeps the GIL busy however slow the bus. `poll` is one round; tests call it
    directly with an injected `clock` instead of starting the thread.
    """

    def __init__(
        self,
        sensors: Sequence[PowerSensor],
        *,
        rate_hz: float = 500.0,
        clock: Callable[[], float] = time.perf_counter,
        name: str = "power",
    ) -> None:
        if rate_hz <= 0:
            raise ValueError(f"rate_hz must be positive, got {rate_hz}")
        self.name = name
        self.rate_hz = rate_hz
        self._sensors = tuple(sensors)
        self._clock = clock
        self._integrators = [_Integrator() for _ in self._sensors]
        self._rounds = 0
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._crash: Exception | None = None

    def start(self) -> None:
        """Start the sampling thread (once)."""
        if self._thread is not None:
            raise RuntimeError(f"{self.name}: sampler already started")
        self._thread = threading.Thread(target=self._run, name=f"{self.name}-sampler", daemon=True)
        self._thread.start()

    def poll(self) -> None:
        """Read every sensor once; a failed read marks that sensor, it does not raise."""
        for sensor, integrator in zip(self._sensors, self._integrators, strict=True):
            try:
                reading = sensor.read()
            except DeviceError:
                with self._lock:
                    integrator.fail()
                continue
            t = self._clock()
            with self._lock:
                integrator.add(t, reading)
        with self._lock:
            self._rounds += 1

    def take(self) -> PowerReading:
        """Everything sampled since the previous call, and start a new interval.

        Raises DeviceError if the sampling thread has died.
        """
        if self._crash is not None:
            raise DeviceError(f"{self.name}: sampling thread died: {self._crash!r}") from self._crash
        with self._lock:
            taken = [integrator.take() for integrator in self._integrators]
            rounds, self._rounds = self._rounds, 0
        power, energy, peak, ok = zip(*taken, strict=True) if taken else ((), (), (), ())
        return PowerReading(tuple(power), tuple(energy), tuple(peak), tuple(ok), rounds)

    def close(self) -> None:
        """Stop and join the thread. Safe to call twice."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join()

    def _run(self) -> None:
        period_s = 1.0 / self.rate_hz
        deadline = time.perf_counter()
        try:
            while not self._stop.is_set():
                self.poll()
                deadline += period_s
                now = time.perf_counter()
                deadline = max(deadline, now)  # late: keep the grid, skip the missed slots
                self._stop.wait(max(deadline - now, MIN_SLEEP_S))
        except Exception as exc:  # reported by take(); the rig decides what it means
            self._crash = exc
