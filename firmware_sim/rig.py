"""The virtual controller on its bench: firmware, motors, arm and power analyzer, timer-driven.

Time is an integer tick count (the control timer). Each tick:

1. **ISR** — the firmware samples the encoders (the arm as it is at the start of the tick), runs
   the computed-torque law and writes new PWM duties, which take effect at the *next* tick: one
   tick of sample → compute → PWM latency, as on a timer-triggered MCU.
2. **Hardware** — the arm and motors run ``substeps`` RK4 steps (4 kHz by default; see
   :mod:`firmware_sim.plant` for why that is converged) under the duties latched last tick; the
   power analyzer samples the supply at each step.
3. **Main loop** — between interrupts the firmware services its link (the protocol's device
   endpoint), hands new setpoints to the reference generator, and sends telemetry and analyzer
   readings.

The firmware is the C one (``firmware_sim/firmware/c``, an extension) where it is built, else the
Python model it is held to bit for bit (:mod:`firmware_sim.firmware.native`); ``RigConfig.firmware``
picks either. With the C firmware on a serial or CAN link the whole device is C — the ISR, the
session endpoint, the receive budget, the framing or CAN mapping and Telemetry
(:class:`~firmware_sim.firmware.native_protocol.NativeDevice`); with the model, the ISR here drives
:class:`~protocol.session.DeviceEndpoint` on the transport's own budget and framing. Both put the
same bytes on the wire every tick (``tests/test_firmware_c_device.py``). :meth:`Rig.attach` makes a
rig without a link the plant of a device that runs elsewhere (a processor in the loop).

While the controller is disabled its outputs are off and the joints' holding brakes (spring-applied,
released when the drive is enabled, as on industrial joints — an assumption of this model) hold the
arm where it is; only the board draws from the supply.

``run(ticks)`` is lockstep: as fast as the host computer allows, bit-identical across runs.
:func:`run_realtime` paces ticks by a clock (hybrid sleep/spin) and reports lateness and
overruns; it never shifts the timeline — tick k is due at start + k·T whatever happened before.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import struct
import time
from array import array
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Protocol

from firmware_sim.analyzer import AnalyzerConfig, PowerAnalyzer, Reading
from firmware_sim.errors import SimConfigError
from firmware_sim.firmware import native_protocol
from firmware_sim.firmware.constants import FirmwareConstants, build_constants
from firmware_sim.firmware.controller import QUEUE_CAPACITY, FixedSetpoint
from firmware_sim.firmware.fixedpoint import round_shift
from firmware_sim.firmware.native import (
    DEFAULT_FIRMWARE,
    FirmwareController,
    FirmwareName,
    FirmwareReference,
    firmware,
)
from firmware_sim.firmware.native_protocol import NativeDevice
from firmware_sim.hardware import Hardware
from firmware_sim.motor import Motors
from firmware_sim.plant import ArmParameters, ArmPlant
from firmware_sim.sensors import CurrentAdc, Encoders
from protocol.limits import Limits
from protocol.messages import (
    ANGLE,
    CURRENT,
    ENERGY,
    POWER,
    POWER_RANGE,
    TORQUE,
    VELOCITY,
    AnalyzerFlags,
    AnalyzerReading,
    DeviceState,
    FaultCode,
    FaultFlags,
    JointAxis,
    JointInfo,
    Setpoint,
    Telemetry,
)
from protocol.robot import Actuator, Robot
from protocol.session import DeviceConfig, DeviceEndpoint, tick_lead
from protocol.transport.base import Transport
from protocol.transport.can import CanTransport
from protocol.transport.serial import SerialTransport

__all__ = [
    "LOOP_LATENCY_TICKS",
    "Device",
    "Pacer",
    "Rig",
    "RigConfig",
    "TimingStats",
    "check_initial_pose",
    "run_realtime",
]

HISTOGRAM_BINS = 100_000  # the pacer's lateness histogram: 1 µs bins, up to 100 ms
LOOP_LATENCY_TICKS = 1  # encoders sampled at a tick's start act through the duties of the next tick


class Device(Protocol):
    """The firmware's whole device as the rig drives it every tick (:meth:`Rig.attach`): the C
    device in process (:class:`~firmware_sim.firmware.native_protocol.NativeDevice`), or one on
    another processor. ``isr`` takes the encoder counts of the tick and answers the duties (Q15);
    ``analyzer`` is given each reading of the tick in wire counts; ``main_loop`` follows, with the
    current ADC's counts on a Telemetry tick (else ``None``). The rest is read for status lines."""

    @property
    def enabled(self) -> bool: ...
    @property
    def rx_dropped(self) -> int: ...
    @property
    def state(self) -> DeviceState: ...
    @property
    def faults(self) -> FaultFlags: ...
    @property
    def taken(self) -> int: ...
    @property
    def streams_ended(self) -> int: ...
    def isr(self, counts: list[int], /) -> Sequence[int]: ...
    def analyzer(self, power: int, energy: int, power_range: int, flags: int, /) -> None: ...
    def main_loop(self, adc_counts: Sequence[int] | None, /) -> None: ...


@dataclass(frozen=True, slots=True)
class RigConfig:
    rate_hz: int = 1000
    substeps: int = 4
    telemetry_ticks: int = 10
    natural_frequency_hz: float = 8.0
    damping: float = 1.0
    initial_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    device: DeviceConfig = field(default_factory=DeviceConfig)  # its control_rate_hz: the rig sets rate_hz
    analyzer: AnalyzerConfig = field(default_factory=AnalyzerConfig)  # its sample rate: the plant steps'
    firmware: FirmwareName = DEFAULT_FIRMWARE  # "c" (where built) or "python": the same integers


@dataclass
class Energy:
    """Integrals over the run (J), from the plant's own signals (trapezoidal over plant steps)."""

    supply: float = 0.0
    copper: float = 0.0
    shaft: float = 0.0  # Σ kt·i·ω_motor
    joint: float = 0.0  # Σ τ·ω at the joints
    friction: float = 0.0


class Rig:
    """Firmware + hardware of one controller; ``transport`` is the device side of its link (or
    ``None`` to drive it directly through :attr:`endpoint`-less calls in tests)."""

    def __init__(
        self,
        robot: Robot,
        transport: Transport | None,
        config: RigConfig | None = None,
        actuator: Actuator | None = None,
    ) -> None:
        self.robot = robot
        self.config = cfg = config or RigConfig()
        self.actuator = a = actuator or robot.actuator
        check_initial_pose(robot, cfg.initial_deg)
        plant_rate = float(cfg.rate_hz * cfg.substeps)
        if cfg.analyzer.sample_rate_hz != plant_rate:  # the analyzer samples at every plant step
            cfg = self.config = dataclasses.replace(
                cfg, analyzer=dataclasses.replace(cfg.analyzer, sample_rate_hz=plant_rate)
            )
        if cfg.device.control_rate_hz != cfg.rate_hz:  # the device reports the rate it ticks at
            cfg = self.config = dataclasses.replace(
                cfg, device=dataclasses.replace(cfg.device, control_rate_hz=cfg.rate_hz)
            )
        self.k: FirmwareConstants = build_constants(
            robot, a, rate_hz=cfg.rate_hz, natural_frequency_hz=cfg.natural_frequency_hz, damping=cfg.damping
        )
        self.plant = ArmPlant(ArmParameters.of(robot, a))
        self.motors = Motors(a, self.plant.p.coulomb_speed)
        self.hardware = Hardware(self.plant, self.motors)
        self.encoders = Encoders(a)
        self.adc = CurrentAdc(a)
        self.analyzer = PowerAnalyzer(cfg.analyzer)
        fw = firmware(cfg.firmware)  # SimConfigError for "c" where it is not built
        self.firmware: FirmwareName = fw.name
        try:
            self.controller: FirmwareController = fw.controller(self.k)
            self.reference: FirmwareReference = fw.reference(self.k)
        except ValueError as exc:  # constants outside the ranges the C firmware's bounds are proven in
            raise SimConfigError(f"{exc} (the firmware 'python' runs them)") from exc
        self._from_wire = fw.from_wire
        if transport is not None and cfg.device.fifo_depth > QUEUE_CAPACITY:
            raise SimConfigError(
                f"a FIFO depth of {cfg.device.fifo_depth} setpoints is beyond the {QUEUE_CAPACITY} the "
                "firmware's reference holds"
            )
        self._direct: deque[FixedSetpoint] = deque()  # setpoints of command(), not yet in the reference
        self.limits: Limits = self.k.limits
        # Telemetry's current in wire counts: ADC count n is n · range / 2^(bits−1) A, in integers
        self.adc_range_counts = max(1, round(a.current_adc_range_a * CURRENT.factor))
        self.adc_shift = a.current_adc_bits - 1
        q0 = tuple(math.radians(d) for d in cfg.initial_deg)
        self.state = (q0[0], q0[1], q0[2], 0.0, 0.0, 0.0)
        self.tick = 0
        self.dt = 1.0 / (cfg.rate_hz * cfg.substeps)
        self.duty_latched = (0.0, 0.0, 0.0)  # what the bridge applies during this tick
        self.energy = Energy()
        self.controller.prime(self.encoders.read(self.state[:3]))
        self._start_at()
        # The device: the C firmware's whole device (ISR, session, link, Telemetry) where it is built
        # and the link is serial or CAN; else the ISR here with the Python endpoint and framing.
        self.device: Device | None = None
        self.endpoint: DeviceEndpoint | NativeDevice | None = None
        if (
            transport is not None
            and fw.name == "c"
            and native_protocol.AVAILABLE
            and isinstance(transport, SerialTransport | CanTransport)
        ):
            self.device = self.endpoint = NativeDevice(
                transport,
                cfg.device,
                self.controller,
                self.reference,
                joint_info=self.joint_info(),
                telemetry_ticks=cfg.telemetry_ticks,
                adc_range_counts=self.adc_range_counts,
                adc_shift=self.adc_shift,
            )
        elif transport is not None:
            self.endpoint = DeviceEndpoint(
                transport,
                cfg.device,
                on_accept=self._accept,
                on_clear=self._hold,
                joint_info=self.joint_info(),
                on_end=self._end,
                reference=self._reference_rad,
            )
        self.enabled = False
        self._saturated = 0  # bit j: joint j saturated in a tick since the last telemetry
        self._state_seen = DeviceState.DISABLED
        self._digest = hashlib.sha256()
        self.log_digest = True
        self.last_reading: Reading | None = None

    # --- one tick ----------------------------------------------------------------------------------

    def step(self) -> None:
        """One control period: ISR, hardware, main loop."""
        if self.device is not None:
            self._step_device(self.device)
            return
        tick = self.tick
        counts = self.encoders.read(self.state[:3])
        active = (self.endpoint is None or self.endpoint.state is not DeviceState.DISABLED) and self.enabled
        if self._direct:
            self._feed(tick, active)
        duty_q15 = self.controller.isr(counts, self.reference if active else None, tick)
        if active:
            self._saturated |= self.controller.saturated
        self._drive(tick, counts, duty_q15)
        if self.endpoint is not None:
            self._main_loop(tick)
        self.tick = tick + 1

    def attach(self, device: Device) -> None:
        """Drive ``device`` instead of this rig's own firmware, from the next tick: a rig made
        without a link (``transport`` None) becomes the plant of a firmware that runs elsewhere (a
        processor in the loop). The integer log is then not kept (its torques are the device's), and
        :attr:`endpoint` stays ``None``: the device's session is its own."""
        if self.endpoint is not None:
            raise SimConfigError(
                "this rig already runs a firmware on its link: attach a device to a rig without one"
            )
        self.device = device
        self.log_digest = False

    def _step_device(self, device: Device) -> None:
        """One control period of the C device: its ISR, the hardware, its main loop."""
        tick = self.tick
        counts = self.encoders.read(self.state[:3])
        self._drive(tick, counts, device.isr(counts))  # outputs on or braked as the last main loop left them
        adc = self._adc() if tick % self.config.telemetry_ticks == 0 else None
        device.main_loop(adc)
        self.enabled = device.enabled
        self.tick = tick + 1

    def _drive(self, tick: int, counts: list[int], duty_q15: Sequence[int]) -> None:
        """The ISR's outputs of ``tick`` logged, the hardware's tick under last tick's duties, and
        these duties latched for the next."""
        if self.log_digest:
            self._digest.update(
                struct.pack("<I3i3i3i", tick & 0xFFFFFFFF, *counts, *duty_q15, *self.controller.torque)
            )
        self._hardware()
        self.duty_latched = tuple(self.motors.clamp(d / 32768) for d in duty_q15)  # type: ignore[assignment]

    def run(self, ticks: int) -> None:
        """Lockstep: ``ticks`` control periods as fast as possible."""
        for _ in range(ticks):
            self.step()

    def _hardware(self) -> None:
        if not self.enabled:  # outputs off: the joints' holding brakes hold the arm (see module doc)
            self._braked()
            return
        result = self.hardware.tick(self.state, self.duty_latched, self.config.substeps, self.dt)
        self.state = result.state
        e, energy = result.energies, self.energy
        energy.supply += e[0]
        energy.copper += e[1]
        energy.shaft += e[2]
        energy.joint += e[3]
        energy.friction += e[4]
        self._analyze(result.supply_currents)

    def _braked(self) -> None:
        q = self.state
        self.state = (q[0], q[1], q[2], 0.0, 0.0, 0.0)
        board = self.actuator.quiescent_a
        self.energy.supply += self.actuator.supply_v * board * self.dt * self.config.substeps
        self._analyze((board,) * self.config.substeps)

    def _analyze(self, supply_currents: tuple[float, ...]) -> None:
        for reading in self.analyzer.sample_block(self.actuator.supply_v, supply_currents):
            self.last_reading = reading
            self._publish(reading)

    # --- main loop ---------------------------------------------------------------------------------

    def _main_loop(self, tick: int) -> None:
        ep = self.endpoint
        assert isinstance(ep, DeviceEndpoint)
        ep.service(tick)
        state = ep.state
        if state is not self._state_seen:
            if state is DeviceState.DISABLED:
                self.enabled = False
            elif self._state_seen is DeviceState.DISABLED:  # enabling: hold where the arm is
                self.enabled = True
                self._start_at()
            if state is not DeviceState.STREAMING:
                self._hold()  # stop, fault or new session: decelerate and hold
            self._state_seen = state
        if state is DeviceState.STREAMING:
            ep.take_due(tick)
        if tick % self.config.telemetry_ticks == 0:
            self._telemetry()

    def telemetry(self) -> Telemetry:
        """The Telemetry this controller would send now: the firmware's own positions and velocities
        (what it controls with), the ADC's currents, the last analyzer reading's power, and the
        joints that saturated since the last one sent."""
        c = self.controller
        reading = self.last_reading
        return Telemetry(
            self.tick & 0xFFFFFFFF,
            reading.power_w if reading else math.nan,
            self._saturated,
            self.rx_dropped & 0xFFFF,
            tuple(p / 2**28 for p in c.position),  # exactly the wire counts it encodes to (see below)
            tuple(v / 2**16 for v in c.velocity),
            tuple(n / CURRENT.factor for n in self.current_counts(self._adc())),
        )

    def _adc(self) -> list[int]:
        """The current ADC's reading now (of the currents the bridge drives during this tick)."""
        return self.adc.read(self.motors.sample(self.duty_latched, self.state[3:]).current)

    def current_counts(self, adc: list[int]) -> list[int]:
        """Telemetry's currents in wire counts (0.1 mA) of ADC counts, in integers as the firmware
        has them: n · range / 2^(bits−1), rounded half to even and saturated to the field.

        The Q28 positions and Q16 velocities go out as p / 2²⁸ and v / 2¹⁶: both are exact doubles,
        and so are their products with the wire's 10⁶ and 10³ (under 53 bits), so the wire's encoder
        rounds the exact quotient half to even, as the C device's integers do."""
        lo, hi = CURRENT.raw_range
        r, s = self.adc_range_counts, self.adc_shift
        return [min(max(round_shift(n * r, s), lo), hi) for n in adc]

    @property
    def rx_dropped(self) -> int:
        """What the link's receive buffer has dropped since power-up (bytes or frames)."""
        if self.device is not None:
            return self.device.rx_dropped
        return self.endpoint.transport.rx_dropped if self.endpoint is not None else 0

    def _telemetry(self) -> None:
        assert self.endpoint is not None
        self.endpoint.transport.send(self.telemetry())
        self._saturated = 0

    def _publish(self, reading: Reading) -> None:
        if self.endpoint is None and self.device is None:
            return
        flags = AnalyzerFlags.OVER_RANGE if reading.over_range else AnalyzerFlags.NONE
        if reading.auto_range:
            flags |= AnalyzerFlags.AUTO_RANGE
        if self.device is not None:  # the instrument's reading in counts, as the wire carries it
            self.device.analyzer(
                POWER.encode(reading.power_w),
                ENERGY.encode(reading.energy_j),
                POWER_RANGE.encode(reading.power_range_w),
                int(flags),
            )
            return
        assert self.endpoint is not None
        self.endpoint.transport.send(
            AnalyzerReading(
                self.tick & 0xFFFFFFFF, reading.power_w, reading.energy_j, reading.power_range_w, flags
            )
        )

    def _accept(self, sp: Setpoint) -> None:
        if not self.enabled:  # accepted while the rig still thinks it is disabled: enable first
            self.enabled = True
            self._start_at()
        # never full: every setpoint the reference holds is one the endpoint's FIFO holds, and the
        # reference takes it when the endpoint does: its 32-bit target tick is placed on the
        # firmware's tick line by the endpoint's own comparison (tick_lead, modulo 2³²)
        self.reference.push(self._fixed(sp, self.tick + tick_lead(sp.target_tick, self.tick)))

    def _start_at(self) -> None:
        """Hold where the arm is (power-up, enable): the reference starts at the sensed position."""
        self._direct.clear()
        self.reference.start_at(self.controller.position)

    def _hold(self) -> None:
        self._direct.clear()
        self.reference.hold()

    def _feed(self, tick: int, active: bool) -> None:
        """Hand :meth:`command`'s setpoints to the reference while it has room, before the ISR of
        ``tick``. That is what pushing them all at once did, unless more than its queue holds are due
        at one tick; that is refused (SimConfigError) rather than run otherwise."""
        ref, direct = self.reference, self._direct
        while direct and ref.queued < QUEUE_CAPACITY:
            ref.push(direct.popleft())
        if direct and active and ref.due(tick) == QUEUE_CAPACITY:
            raise SimConfigError(
                f"more than {QUEUE_CAPACITY} commanded setpoints are due at tick {tick}: the reference "
                f"holds {QUEUE_CAPACITY} (the endpoint's FIFO depth); command fewer at a time"
            )

    def _fixed(self, sp: Setpoint, target_tick: int) -> FixedSetpoint:
        """Wire integers of a decoded setpoint (exactly what the frame carried), in firmware units,
        due at ``target_tick``."""
        return self._from_wire(
            target_tick,
            tuple(ANGLE.encode(x) for x in sp.position),
            tuple(VELOCITY.encode(x) for x in sp.velocity),
            tuple(TORQUE.encode(x) for x in sp.torque),
        )

    def _end(self, last: Setpoint) -> None:
        """The stream ran dry after ``last``: take in what is due now (a setpoint accepted after its
        target tick is applied at once), then decelerate from its velocity and hold."""
        if not self.reference.holding:
            self.reference.update(self.tick)
        self.reference.hold()

    def _reference_rad(self) -> tuple[float, ...]:
        """Where the reference generator is now (rad per joint): what a stream's first setpoint is
        judged from."""
        return tuple(p / 2**28 for p in self.reference.position)

    def _validate(self, sp: Setpoint) -> FaultCode | None:
        """The device's limit rule (:mod:`protocol.limits`) for a setpoint, as the wire carries it."""
        return self.limits.violation(sp)

    def joint_info(self) -> JointInfo:
        """What this controller announces at a handshake: its three joints in order, their limits,
        and the position loop's ωn and ζ as the integer gains give them, with its latency."""
        k = self.k
        wn = math.sqrt(k.kp_q16 / 2**16)
        return self.limits.to_joint_info(
            axes=(JointAxis.BASE_YAW, JointAxis.SHOULDER, JointAxis.ELBOW),
            natural_frequency=wn,
            damping=k.kd_q16 / 2**16 / (2 * wn),
            latency_ticks=LOOP_LATENCY_TICKS,
        )

    # --- direct control (tests, sweeps) ------------------------------------------------------------

    def enable(self) -> None:
        """Enable without a link (direct API): hold where the arm is."""
        self.enabled = True
        self._start_at()

    def command(
        self,
        target_tick: int,
        position: tuple[float, float, float],
        velocity: tuple[float, float, float] = (0.0, 0.0, 0.0),
        torque: tuple[float, float, float] = (0.0, 0.0, 0.0),
    ) -> None:
        """Queue a setpoint directly (no link), converted exactly as the wire would carry it: joint
        positions (rad), velocities (rad/s) and the torques (N·m) added to the computed torque. The
        rig holds what the reference has no room for (its queue is the endpoint's FIFO depth) and
        hands it on as the reference takes setpoints (see :meth:`_feed`)."""
        self._direct.append(self._fixed(Setpoint(0, target_tick, position, velocity, torque), target_tick))

    def digest(self) -> str:
        """SHA-256 of the integer log (tick, encoder counts, duties, torques) so far."""
        return self._digest.hexdigest()


def check_initial_pose(robot: Robot, initial_deg: tuple[float, float, float]) -> None:
    """Raise :class:`SimConfigError` unless every joint of ``initial_deg`` is inside its limits."""
    lim = robot.limits
    for name, value, (lo, hi) in zip(
        ("θ0", "θ1", "θ2"), initial_deg, (lim.theta0_deg, lim.theta1_deg, lim.theta2_deg), strict=True
    ):
        if not (math.isfinite(value) and lo <= value <= hi):
            raise SimConfigError(
                f"initial pose: {name} = {value:g}° is outside the joint limits [{lo:g}°, {hi:g}°]"
            )


@dataclass(frozen=True, slots=True)
class TimingStats:
    """Lateness of tick starts against their deadlines (s) and ticks that ran past the next one.

    ``longest_work`` is the longest time from a tick's start to the next call of ``wait`` (the
    tick's own work, preemption during it included); ``longest_stall`` the longest gap between two
    consecutive clock reads while spinning, when the process does nothing but read the clock — time
    the machine took away. Overruns with ``longest_work`` under one period came from stalls.
    """

    ticks: int
    p50: float
    p99: float
    max: float
    overruns: int
    longest_work: float = 0.0
    longest_stall: float = 0.0

    def line(self) -> str:
        return (
            f"{self.ticks} ticks, lateness p50 {self.p50 * 1e3:.3f} ms, p99 {self.p99 * 1e3:.3f} ms, "
            f"max {self.max * 1e3:.3f} ms, {self.overruns} overruns; longest tick work "
            f"{self.longest_work * 1e3:.3f} ms, longest stall while spinning "
            f"{self.longest_stall * 1e3:.3f} ms"
        )


class Pacer:
    """Paces ticks by a clock: tick k is due at start + k·T (an overrun never shifts the timeline).

    ``wait(k)`` sleeps in slices of at most ``slice_s`` until ``spin`` before the deadline, then
    spins, and records how late tick k started; a tick starting more than one period late is an
    overrun. The default spins the whole period (``spin`` = 2 ms): on the virtual machines this was
    measured on, any sleep lets the hypervisor park the vCPU, and a sleep of 0.5 ms then oversleeps
    by up to tens of milliseconds (1 in 300); sleeping in 0.2 ms slices gave a p99 lateness of 12 ms,
    spinning 0.000 ms. On a real machine with an idle core, ``spin`` = 0.3 ms saves the CPU.
    """

    def __init__(
        self,
        rate_hz: float,
        clock: Callable[[], float] = time.perf_counter,
        sleep: Callable[[float], None] = time.sleep,
        spin: float = 0.002,
        slice_s: float = 0.0002,
    ) -> None:
        self.period = 1.0 / rate_hz
        self.clock, self.sleep, self.spin, self.slice = clock, sleep, spin, slice_s
        self.start = clock()
        # Lateness in a histogram of 1 µs bins (as cyclictest keeps it): memory stays bounded however
        # long the controller serves; beyond the last bin only the maximum is kept.
        self.histogram = array("Q", bytes(8 * HISTOGRAM_BINS))
        self.ticks = 0
        self.max_late = 0.0
        self.recent: deque[float] = deque(maxlen=1000)  # the last second's lateness, for status lines
        self.overruns = 0
        self.longest_work = 0.0
        self.longest_stall = 0.0
        self._returned: float | None = None

    def wait(self, k: int) -> float:
        deadline = self.start + k * self.period
        clock = self.clock
        now = clock()
        if self._returned is not None and now - self._returned > self.longest_work:
            self.longest_work = now - self._returned
        ahead = deadline - now
        while ahead > self.spin:
            self.sleep(min(self.slice, ahead - self.spin))
            now = clock()
            ahead = deadline - now
        stall = self.longest_stall
        while now < deadline:
            before, now = now, clock()
            if now - before > stall:
                stall = now - before
        self.longest_stall = stall
        late = now - deadline
        self._returned = now
        self.ticks += 1
        self.recent.append(late)
        if late > self.max_late:
            self.max_late = late
        b = int(late * 1e6)
        if b < HISTOGRAM_BINS:  # later than the last bin: counted in ticks, reported as max_late
            self.histogram[b] += 1
        if late > self.period:
            self.overruns += 1
        return late

    def quantile(self, p: float) -> float:
        """The ``p`` quantile of lateness so far (s), to the histogram's 1 µs (upper bin edge)."""
        if self.ticks == 0:
            return 0.0
        rank = min(self.ticks, max(1, math.ceil(p * self.ticks)))
        seen = 0
        for b, n in enumerate(self.histogram):
            seen += n
            if seen >= rank:
                return min((b + 1) * 1e-6, self.max_late)
        return self.max_late

    def stats(self) -> TimingStats:
        return TimingStats(
            self.ticks,
            self.quantile(0.5),
            self.quantile(0.99),
            self.max_late,
            self.overruns,
            self.longest_work,
            self.longest_stall,
        )


def run_realtime(
    rig: Rig,
    seconds: float,
    clock: Callable[[], float] = time.perf_counter,
    sleep: Callable[[float], None] = time.sleep,
) -> TimingStats:
    """Run ``rig`` paced by ``clock`` at its control rate for ``seconds`` (see :class:`Pacer`)."""
    pacer = Pacer(rig.config.rate_hz, clock, sleep)
    for k in range(round(seconds * rig.config.rate_hz)):
        pacer.wait(k)
        rig.step()
    return pacer.stats()
