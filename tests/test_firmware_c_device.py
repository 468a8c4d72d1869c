"""The C device (``firmware_sim/firmware/c/device.c``) against the Python model, every tick.

The rig runs the C firmware's whole device where it is built: the ISR, the session endpoint, the
receive budget, the framing or the CAN mapping and Telemetry, all C (:class:`NativeDevice`). The
Python model is the rig's own ISR with :class:`~protocol.session.DeviceEndpoint` and the transport's
budget and framing. :mod:`firmware_sim.twins` runs the two side by side on real links (a UNIX socket
pair as the serial line, python-can's ``virtual`` bus) under the same hostile host, and compares
everything each tick: the bytes or frames sent, duties, torques, the sensed state, the reference,
the plant, the session's state, faults, counters and FIFO, and the receive path's drops. At least
10⁵ ticks here; the conversions of Telemetry are held to the wire's own encoder; the whole file runs
again on a build under UBSan and ASan.
"""

from __future__ import annotations

import os
import random
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from sanitized import rerun_sanitized

from firmware_sim.errors import SimConfigError
from firmware_sim.firmware import native_protocol as native
from firmware_sim.rig import Rig, RigConfig
from firmware_sim.twins import KNOB_CHOICES, Knobs, Mismatch, run_scenario
from protocol.messages import ANGLE, CURRENT, VELOCITY
from protocol.robot import load_robot
from protocol.session import DeviceConfig
from protocol.transport import SerialTransport
from protocol.transport.socketpair import socket_pair

pytestmark = pytest.mark.skipif(not native.AVAILABLE, reason="the C device extension is not built")

C_DIR = Path(__file__).resolve().parent.parent / "firmware_sim" / "firmware" / "c"
SANITIZED = os.environ.get("ARMSIM_SANITIZED_RUN") == "1"
SCENARIO_TICKS = 200 if SANITIZED else 2500  # the sanitizer re-run checks the C, not the scale
EXAMPLES = 6 if SANITIZED else 40  # 40 × 2,500 = 10⁵ ticks
ROBOT = load_robot()


@st.composite
def knobs(draw: st.DrawFn) -> Knobs:
    return Knobs(
        **{name: draw(st.sampled_from(choices), label=name) for name, choices in KNOB_CHOICES.items()}
    )


@settings(
    max_examples=EXAMPLES, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow]
)
@given(
    link=st.sampled_from(["serial", "can"]),
    seed=st.integers(0, 2**32 - 1),
    knob=knobs(),
    actuator=st.sampled_from([a.name for a in ROBOT.actuators]),
)
def test_the_c_device_is_the_model_tick_by_tick(link: str, seed: int, knob: Knobs, actuator: str) -> None:
    twins = run_scenario(ROBOT, link, seed, knob, SCENARIO_TICKS, actuator=ROBOT.preset(actuator))
    assert twins.ticks == SCENARIO_TICKS
    assert twins.c.rig.device is not None and twins.c.rig.device.tx_dropped == 0


@pytest.mark.skipif(SANITIZED, reason="the traffic's reach is the harness's, not the C's")
def test_the_scenarios_reach_what_they_are_for() -> None:
    """The traffic streams setpoints that are applied, refused ones, faults and recoveries, on
    both links: a differential run of hosts that never got anywhere would compare little."""
    seen: dict[str, set[str]] = {"serial": set(), "can": set()}
    for link in seen:
        for seed in range(3):
            twins = run_scenario(ROBOT, link, seed, Knobs(violate=0.1, commands=0.02, flood=0.002), 3000)
            ep = twins.python.rig.endpoint
            assert ep is not None
            if ep.taken > 30:
                seen[link].add("streamed")
            if ep.rejected:
                seen[link].add("refused")
            if ep.streams_ended or ep.streams_ran_dry:
                seen[link].add("ended")
            if twins.python.rig.rx_dropped:
                seen[link].add("dropped")
    assert all(s >= {"streamed", "refused", "ended"} for s in seen.values()), seen
    assert "dropped" in seen["serial"], seen


def test_a_difference_of_one_count_is_seen(monkeypatch: pytest.MonkeyPatch) -> None:
    """The harness fails on a Telemetry current one count off in the model (so it can fail)."""
    original = Rig.current_counts

    def off_by_one(self: Rig, adc: list[int]) -> list[int]:
        counts = original(self, adc)
        return [counts[0] + 1, *counts[1:]] if self.device is None else counts

    monkeypatch.setattr(Rig, "current_counts", off_by_one)
    with pytest.raises(Mismatch, match="out"):
        run_scenario(ROBOT, "serial", 1, Knobs(), 50)


# --- Telemetry's words in wire counts ------------------------------------------------------------


def device(actuator: str | None = None) -> native.NativeDevice:
    a, b = socket_pair()
    b.close()
    preset = None if actuator is None else ROBOT.preset(actuator)
    rig = Rig(ROBOT, SerialTransport(a), RigConfig(firmware="c"), preset)
    assert rig.device is not None
    return rig.device


def test_angles_and_velocities_are_what_the_wire_encodes() -> None:
    """The C device's ANGLE and VELOCITY counts of Q28 and Q16 words are the wire's own encoder's
    (protocol.fixed, in doubles) of p / 2²⁸ and v / 2¹⁶: rounding half to even, saturating."""
    dev = device()
    rng = random.Random(3)
    edges = [0, 1, -1, 2**31 - 1, -(2**31), 134, -134, 2**27, -(2**27) - 1]
    halves = [(2 * k + 1) * 2**27 // 10**6 for k in range(-50, 50)]  # near the ties of µrad
    for p in edges + halves + [rng.randrange(-(2**31), 2**31) for _ in range(20000)]:
        assert dev.convert(0, p) == ANGLE.encode(p / 2**28), p
    vel_edges = [0, 1, -1, 32, -32, 33, -33, 2**31 - 1, -(2**31), 32767 * 65536 // 1000, -(2**21)]
    for v in (
        vel_edges
        + [rng.randrange(-(2**31), 2**31) for _ in range(20000)]
        + [rng.randrange(-(2**24), 2**24) for _ in range(20000)]
    ):
        assert dev.convert(1, v) == VELOCITY.encode(v / 2**16), v


@pytest.mark.parametrize("actuator", [a.name for a in ROBOT.actuators])
def test_currents_are_the_adc_reading_in_amperes_as_the_wire_encodes_it(actuator: str) -> None:
    """Every count of the actuator's ADC: the C device's Telemetry current, the Python model's and
    the wire's encoder of the ADC's reading in amperes (n × range / 2^(bits−1), in doubles) agree."""
    dev = device(actuator)
    a = ROBOT.preset(actuator)
    rig = Rig(ROBOT, None, RigConfig(firmware="python"), a)
    half = 1 << (a.current_adc_bits - 1)
    per_count = a.current_adc_range_a / half
    counts = list(range(-half, half))
    model = rig.current_counts(counts)
    for n, got in zip(counts, model, strict=True):
        assert dev.convert(2, n) == got == CURRENT.encode(n * per_count), n


def test_telemetry_current_saturates_at_its_field() -> None:
    dev = device()
    assert dev.convert(2, 2**31 - 1) == 32767 and dev.convert(2, -(2**31)) == -32767


# --- refusals ------------------------------------------------------------------------------------


def test_the_c_device_refuses_what_it_cannot_frame_or_hold() -> None:
    rig = Rig(ROBOT, None, RigConfig(firmware="c"))
    a, b = socket_pair()
    link = SerialTransport(a)

    def make(transport: object = link, config: DeviceConfig | None = None, controller: object = None,
             **scales: int) -> native.NativeDevice:  # fmt: skip
        wiring = {"telemetry_ticks": 5, "adc_range_counts": 50000, "adc_shift": 11, **scales}
        return native.NativeDevice(
            transport,  # type: ignore[arg-type]
            config or DeviceConfig(),
            controller or rig.controller,
            rig.reference,
            joint_info=rig.joint_info(),
            **wiring,
        )

    try:
        assert make().rx_dropped == 0
        with pytest.raises(TypeError, match="serial and CAN"):
            make(object())
        for bad in ({"telemetry_ticks": 0}, {"adc_range_counts": 0}, {"adc_shift": 0}, {"adc_shift": 31}):
            with pytest.raises(ValueError, match="refuses"):
                make(**bad)
        with pytest.raises(ValueError, match="session endpoint refuses"):
            make(config=DeviceConfig(fifo_depth=100))
        with pytest.raises(TypeError, match="must be the C firmware's"):
            make(controller=object())
    finally:
        link.close()
        b.close()


# --- under the sanitizers ------------------------------------------------------------------------


def test_built_with_sanitizers_every_test_here_passes(tmp_path: Path) -> None:
    """This file's tests again (scaled down) on a build of the device's extension under
    UndefinedBehaviorSanitizer and AddressSanitizer that aborts on the first finding, without
    Python's ``-fwrapv``: no undefined behaviour and no access out of bounds in the device."""
    if SANITIZED:
        pytest.skip("this is the sanitized run")
    rerun_sanitized(tmp_path, __file__)


def test_a_rig_without_a_link_is_the_plant_of_a_device_attached_to_it() -> None:
    """Rig.attach: the plant of one rig driven by a device built elsewhere moves exactly as a rig
    that runs that device itself (here the other rig's C device; on a processor in the loop, the
    image's), and a rig that has a firmware on a link refuses a second one."""
    from protocol.framing import encode_frame
    from protocol.messages import PROTOCOL_VERSION, SCHEMA_FINGERPRINT, Command, CommandCode, Hello

    ends = [socket_pair() for _ in range(2)]
    own = Rig(ROBOT, SerialTransport(ends[0][0]), RigConfig(initial_deg=(0.0, 30.0, -40.0)))
    donor = Rig(ROBOT, SerialTransport(ends[1][0]), RigConfig(initial_deg=(0.0, 30.0, -40.0)))
    plant = Rig(ROBOT, None, RigConfig(initial_deg=(0.0, 30.0, -40.0)))
    try:
        assert donor.device is not None
        plant.attach(donor.device)
        with pytest.raises(SimConfigError, match="already runs a firmware"):
            own.attach(donor.device)
        seed = own.endpoint.transport.seed if own.endpoint is not None else 0
        for message in (Hello(PROTOCOL_VERSION, SCHEMA_FINGERPRINT, 9), Command(CommandCode.ENABLE, 1)):
            frame = encode_frame(message.ID, 1, message.encode(), seed)
            for _, host in ends:
                host.write(frame)
        for _ in range(400):
            own.step()
            plant.step()
        assert plant.enabled and own.enabled
        assert plant.state == own.state and plant.energy == own.energy
        assert any(v != 0.0 for v in plant.state[3:])  # driven: the brakes released, the arm moved
    finally:
        for device_end, host in ends:
            device_end.close()
            host.close()
