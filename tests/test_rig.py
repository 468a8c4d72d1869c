"""The rig: compiled hardware equals the Python model, runs are bit-identical, energy balances,
the analyzer is within its accuracy, the firmware tracks the paper's path and holds when the
stream stops."""

from __future__ import annotations

import inspect
import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rig_helpers import Bench, smoothed_trajectory, tracking_error

from firmware_sim.firmware.constants import build_constants
from firmware_sim.hardware import tick_python
from firmware_sim.rig import Pacer, Rig, RigConfig, run_realtime
from host.grid import Grid
from host.planning import plan
from host.powermap import power_map
from protocol.messages import VELOCITY, DeviceState, FaultCode, FaultFlags, Setpoint, Telemetry
from protocol.robot import Robot

angle = st.floats(-3.0, 3.0)
speed = st.floats(-4.0, 4.0)
duty = st.floats(-0.95, 0.95)


@settings(max_examples=100, deadline=None)
@given(st.tuples(angle, angle, angle, speed, speed, speed), st.tuples(duty, duty, duty))
def test_compiled_hardware_equals_the_python_model(robot: Robot, state: tuple[float, ...],
                                                    duties: tuple[float, float, float]) -> None:  # fmt: skip
    rig = Rig(robot, None)
    ours = rig.hardware.tick(state, duties, 4, rig.dt)  # type: ignore[arg-type]
    ref = tick_python(rig.plant, rig.motors, state, duties, 4, rig.dt)  # type: ignore[arg-type]
    assert np.allclose(ours.state, ref.state, rtol=1e-12, atol=1e-14)
    assert np.allclose(ours.energies, ref.energies, rtol=1e-10, atol=1e-16)
    assert np.allclose(ours.supply_currents, ref.supply_currents, rtol=1e-12, atol=1e-15)


def scripted_move(robot: Robot) -> Rig:
    rig = Rig(robot, None, RigConfig(initial_deg=(0.0, 10.0, 20.0)))
    rig.enable()
    for k in range(1, 401):
        s = 0.5 - 0.5 * math.cos(math.pi * k / 400)
        w = 0.5 * math.pi / 0.4 * math.sin(math.pi * k / 400)
        rig.command(100 + k, (0.0, math.radians(10 + 40 * s), math.radians(20 - 60 * s)),
                    (0.0, math.radians(40) * w, -math.radians(60) * w))  # fmt: skip
    rig.run(700)
    return rig


def test_lockstep_runs_are_bit_identical(robot: Robot) -> None:
    a, b = scripted_move(robot), scripted_move(robot)
    assert a.digest() == b.digest()
    assert a.state == b.state and a.analyzer.energy == b.analyzer.energy


def test_energy_balances(robot: Robot) -> None:
    rig = Rig(robot, None, RigConfig(initial_deg=(0.0, 10.0, 20.0)))
    start = rig.state
    ke0, pe0 = rig.plant.energy(start)
    rig = scripted_move(robot)
    ke1, pe1 = rig.plant.energy(rig.state)
    e = rig.energy
    seconds = rig.tick / rig.config.rate_hz
    quiescent = rig.actuator.supply_v * rig.actuator.quiescent_a * seconds
    # electrical: what the supply gave the motors is copper loss plus mechanical power at the shafts
    assert e.supply - quiescent == pytest.approx(e.copper + e.shaft, rel=1e-9)
    # the gearbox: τ_joint = N·η·kt·i and ω_motor = N·ω_joint, so the joints receive η of the shaft
    # power (η both ways, as the motor model states); the rest is the gearbox's loss
    assert e.copper > 0 and abs(e.shaft) > 1e-3 * e.supply
    assert e.joint == pytest.approx(rig.actuator.efficiency * e.shaft, rel=1e-9)
    # mechanical: work at the joints went into the arm's energy and friction
    assert e.joint == pytest.approx((ke1 + pe1) - (ke0 + pe0) + e.friction, abs=1e-6 * e.supply)


def test_analyzer_within_its_accuracy(robot: Robot) -> None:
    rig = scripted_move(robot)
    readings = rig.analyzer.readings
    assert len(readings) == round(rig.tick / rig.config.rate_hz / rig.config.analyzer.update_interval_s)
    assert_analyzer_agrees(rig)
    assert readings[-1].energy_pos_j >= readings[-1].energy_j and readings[-1].energy_neg_j <= 0


def test_analyzer_ranges_and_over_range() -> None:
    from firmware_sim.analyzer import AnalyzerConfig, PowerAnalyzer

    meter = PowerAnalyzer(AnalyzerConfig(sample_rate_hz=1000, update_interval_s=0.01, current_range=0.05))
    out = [meter.sample(5.0, 0.2) for _ in range(10)]  # 0.2 A on the 50 mA range: 400%
    first = out[-1]
    assert first is not None and first.over_range and meter.current_range == 0.1  # one range up
    for _ in range(30):
        meter.sample(5.0, 0.2)
    assert meter.current_range == 0.2 and not meter.readings[-1].over_range  # settled: 0.2 A ≤ 110%
    for _ in range(100):
        meter.sample(5.0, 0.001)  # tiny current: ranges back down
    assert meter.current_range <= 0.01
    assert meter.readings[-1].power_w == pytest.approx(0.005, abs=meter.accuracy(0.005) + 1e-4)


def equal_time_path(robot: Robot) -> np.ndarray:
    grid = Grid.for_robot(robot, "1")
    costs = power_map(robot, grid)
    start, goal = grid.index_of(("0", "0"), "s"), grid.index_of(("90", "0"), "g")
    result = plan(costs, grid, start, goal, "equal-time", velocity_limit_rad_s=robot.limits.velocity_rad_s)
    return np.radians(result.path_deg)


def test_tracks_the_equal_time_path_over_the_link(robot: Robot) -> None:
    bench = Bench(robot)
    try:
        bench.host.connect()
        bench.host.enable()
        t, q, qd = smoothed_trajectory(equal_time_path(robot), robot.limits.velocity_rad_s, 1000)
        assert np.max(np.abs(qd)) <= robot.limits.velocity_rad_s + 1e-9
        first = bench.stream(t, q, qd, every=10)
        streamed = len(range(0, len(t), 10))
        end = first + round(t[-1] * 1000)
        bench.host.wait_until(lambda: bench.rig.tick > end + 50, timeout=10.0)
        assert bench.host.stream_ends == 1  # it ran dry at its last setpoint: holding, no fault
        assert bench.host.stop().state is DeviceState.HOLDING
        for _ in range(300):
            bench.tick()
        worst = tracking_error(bench.truth, first, t, q, 1000)
        print(f"max tracking error {worst:.5f} rad ({math.degrees(worst):.3f}°)")
        assert worst < math.radians(1.0)
        final = bench.rig.state
        assert abs(final[1] - math.radians(90)) < math.radians(0.2) and abs(final[2]) < math.radians(0.2)
        assert bench.rig.endpoint is not None and bench.rig.endpoint.applied == streamed
        assert bench.host.applied == streamed  # the count the device reports, exact
        assert_analyzer_agrees(bench.rig)
    finally:
        bench.close()


def assert_analyzer_agrees(rig: Rig) -> None:
    """The analyzer's WP against the plant's own integral of supply power, within ±(0.05% of
    reading + 0.1% of range) summed over its update intervals."""
    readings = rig.analyzer.readings
    interval = rig.config.analyzer.update_interval_s
    measured_s = readings[-1].time_s
    allowed = sum(0.0005 * abs(r.power_w) + 0.001 * r.power_range_w for r in readings) * interval
    true = rig.energy.supply * measured_s / (rig.tick / rig.config.rate_hz)  # the same span of time
    assert abs(readings[-1].energy_j - true) <= allowed, (readings[-1].energy_j, true, allowed)


def motion_that_stops_arriving(bench: Bench, spacing: int = 10) -> None:
    """A steady motion of the shoulder whose setpoints simply stop, mid-move (0.02 rad per setpoint,
    ``spacing`` ticks apart: 2 rad/s at 10)."""
    bench.host.connect()
    bench.host.enable()
    speed = 0.02 * bench.config.rate_hz / spacing
    for k in range(30):
        bench.host.submit(
            bench.rig.tick + 20 + spacing * k, (0.0, 0.02 * k, 0.0), (0.0, speed, 0.0), (0.0,) * 3
        )
    bench.host.wait_until(lambda: bench.host.acked == 30, timeout=5.0)


def assert_held_still(bench: Bench) -> None:
    still = bench.truth[-1]
    assert abs(still[4]) < 1e-3 and abs(still[5]) < 1e-3  # at rest
    drift = abs(bench.truth[-1][1] - bench.truth[-500][1])
    assert drift < 1e-3  # held, not sagging under gravity


def test_a_stream_that_stops_arriving_ends_decelerates_and_holds_against_gravity(robot: Robot) -> None:
    bench = Bench(robot)
    try:
        motion_that_stops_arriving(bench)
        for _ in range(1500):  # the host stays alive (heartbeats) but sends nothing more
            bench.tick()
            bench.host.pump()
        ep = bench.rig.endpoint
        assert ep is not None and ep.state is DeviceState.HOLDING and ep.faults == FaultFlags.NONE
        end = bench.host.last_stream_end
        assert end is not None and end.last_seq == 29 and bench.host.stream_ends == 1
        # it decelerated from the last setpoint's 2 rad/s at the hold deceleration: it stops
        # v²/(2a) beyond the last setpoint's position, not further
        hold = inspect.signature(build_constants).parameters["hold_deceleration"].default
        overshoot = bench.truth[-1][1] - 0.02 * 29
        assert 0.0 < overshoot < 2.0**2 / (2 * hold) + 0.02
        assert_held_still(bench)
    finally:
        bench.close()


def test_watchdog_decelerates_and_holds_when_the_host_falls_silent(robot: Robot) -> None:
    bench = Bench(robot)
    try:
        motion_that_stops_arriving(bench, spacing=25)  # 0.75 s of motion queued: beyond the watchdog
        for _ in range(1500):  # the host is gone: no message at all
            bench.tick()
        ep = bench.rig.endpoint
        assert ep is not None and ep.state is DeviceState.FAULT and ep.faults & FaultFlags.WATCHDOG
        assert_held_still(bench)
    finally:
        bench.close()


def test_realtime_mode_reports_plausible_statistics(robot: Robot) -> None:
    rig = Rig(robot, None)
    rig.enable()
    stats = run_realtime(rig, 0.2)
    assert stats.ticks == 200 and rig.tick == 200
    assert 0.0 <= stats.p50 <= stats.p99 <= stats.max < 1.0
    assert stats.overruns <= stats.ticks


class StallingClock:
    """A clock that advances 1 µs per read and, once, jumps ``stall`` s when it passes ``at``."""

    def __init__(self, at: float, stall: float) -> None:
        self.now, self.at, self.stall = 0.0, at, stall

    def __call__(self) -> float:
        self.now += 1e-6
        if self.now >= self.at > 0.0:
            self.now += self.stall
            self.at = 0.0
        return self.now


def test_pacer_keeps_the_timeline_through_a_stall_and_attributes_it() -> None:
    period, work, stall = 1e-3, 0.2e-3, 3.5e-3
    clock = StallingClock(at=10.5e-3, stall=stall)
    pacer = Pacer(1000.0, clock, sleep=lambda s: None)
    starts = []
    for k in range(40):
        pacer.wait(k)
        starts.append(clock.now)
        clock.now += work  # the tick's own work
    stats = pacer.stats()
    # The process lost the CPU while spinning for tick 11 (due 11 ms) and came back at 14 ms; ticks
    # 11, 12 and 13 then start 3.0, 2.2 and 1.4 ms late (overruns), tick 14 0.6 ms late, and tick 15
    # is on its original deadline: the timeline did not shift.
    late = [start - pacer.start - k * period for k, start in enumerate(starts)]
    assert [k for k, lt in enumerate(late) if lt > period] == [11, 12, 13]
    assert stats.overruns == 3
    assert stats.max == pytest.approx(stall - 0.5e-3, abs=20e-6)
    assert all(abs(lt) < 20e-6 for lt in late[15:])
    assert stats.longest_stall == pytest.approx(stall, abs=5e-6)
    assert stats.longest_work == pytest.approx(work, abs=5e-6)


def test_pacer_quantiles_match_exact_order_statistics_to_one_microsecond() -> None:
    # Lateness drawn from a known list by a scripted clock; the histogram's quantiles against the
    # exact order statistics of that list (its sorted values and statistics.median).
    import random
    import statistics

    rng = random.Random(7)
    wanted = [rng.expovariate(1 / 40e-6) for _ in range(5000)]  # mean 40 µs, long tail
    clock = ManualClockFor(wanted, period=1e-3)
    pacer = Pacer(1000.0, clock, sleep=lambda s: None, spin=0.0)
    for k in range(len(wanted)):
        pacer.wait(k)
    stats = pacer.stats()
    exact = sorted(wanted)
    assert stats.ticks == len(wanted) and stats.max == pytest.approx(exact[-1], abs=1e-9)
    assert abs(stats.p50 - statistics.median(exact)) <= 1.01e-6
    assert abs(stats.p99 - exact[int(0.99 * len(exact)) - 1]) <= 1.01e-6
    assert len(pacer.recent) == pacer.recent.maxlen < len(wanted)  # only the last second is kept


class ManualClockFor:
    """Returns each tick's deadline plus the wanted lateness once the pacer starts waiting."""

    def __init__(self, lateness: list[float], period: float) -> None:
        self.lateness, self.period, self.k, self.reads = lateness, period, 0, 0

    def __call__(self) -> float:
        self.reads += 1
        if self.reads == 1:
            return 0.0  # the pacer's start
        if self.reads % 2 == 0:
            return self.k * self.period - 1e-9  # entering wait(k): just before the deadline
        late = self.k * self.period + self.lateness[self.k]
        self.k += 1
        return late


def test_analyzer_keeps_a_bounded_history_when_asked(robot: Robot) -> None:
    from firmware_sim.analyzer import AnalyzerConfig

    rig = Rig(robot, None, RigConfig(analyzer=AnalyzerConfig(keep_readings=10)))
    full = Rig(robot, None)
    for r in (rig, full):
        r.enable()
        for _ in range(3000):  # 60 readings at 20 Hz
            r.step()
    assert 10 <= len(rig.analyzer.readings) <= 20 and len(full.analyzer.readings) == 60
    assert rig.analyzer.readings[-10:] == full.analyzer.readings[-10:]  # the newest, unchanged


@pytest.mark.parametrize("vmax", [2.1, 2.1236, 1.0004])
def test_a_setpoint_at_the_limit_passes_whatever_the_limits_digits(robot: Robot, vmax: float) -> None:
    # The host moves at exactly the limit and the wire carries the nearest 1 mrad/s, which may lie
    # above a limit that is not a whole number of mrad/s: that setpoint is the limit, and passes;
    # one wire count more is beyond it.
    import dataclasses

    limited = dataclasses.replace(robot, limits=dataclasses.replace(robot.limits, velocity_rad_s=vmax))
    rig = Rig(limited, None)
    pose = (0.0, 1.0, 0.0)
    at = Setpoint(0, 0, pose, (0.0, vmax, -vmax), (0.0,) * 3)
    assert rig._validate(at) is None
    over = math.ceil(vmax / VELOCITY.scale - 1e-9) * VELOCITY.scale + VELOCITY.scale
    assert rig._validate(Setpoint(0, 0, pose, (0.0, over, 0.0), (0.0,) * 3)) is FaultCode.VELOCITY_LIMIT


@pytest.mark.parametrize("keep", [0, -5])
def test_analyzer_refuses_a_history_it_cannot_keep(keep: int) -> None:
    from firmware_sim.analyzer import AnalyzerConfig, PowerAnalyzer
    from firmware_sim.errors import SimConfigError

    with pytest.raises(SimConfigError, match="keep_readings"):
        PowerAnalyzer(AnalyzerConfig(keep_readings=keep))


def second_order_step(t: float, wn: float, zeta: float) -> float:
    """The unit step response of ë + 2ζωn ė + ωn² e = 0 from e = 1, ė = 0: 1 − e(t)."""
    if abs(zeta - 1.0) < 1e-6:
        return 1.0 - (1.0 + wn * t) * math.exp(-wn * t)
    if zeta < 1.0:
        wd = wn * math.sqrt(1.0 - zeta * zeta)
        return 1.0 - math.exp(-zeta * wn * t) * (math.cos(wd * t) + zeta * wn / wd * math.sin(wd * t))
    s = wn * math.sqrt(zeta * zeta - 1.0)
    return 1.0 - math.exp(-zeta * wn * t) * (math.cosh(s * t) + zeta * wn / s * math.sinh(s * t))


@pytest.mark.parametrize("preset", ["micro-gearmotor", "sts3215"])
@pytest.mark.parametrize("joint", [0, 1, 2])
def test_the_announced_position_loop_describes_the_step_response(
    robot: Robot, preset: str, joint: int
) -> None:
    # JointInfo's ωn and ζ against the closed-form response of the error dynamics they state: a
    # 0.02 rad step of one joint's reference, the arm's true angle over 0.4 s. What the closed form
    # leaves out (one tick of latency, the velocity filter, friction) costs at most a fifth of the
    # step; a loop announced in Hz instead of rad/s, or with ζ off by half, misses by far more.
    rig = Rig(robot, None, RigConfig(initial_deg=(0.0, 45.0, 30.0)), actuator=robot.preset(preset))
    rig.enable()
    rig.run(500)
    info = rig.joint_info()
    step = 0.02
    target = [p / 2**28 for p in rig.controller.position]
    target[joint] += step
    start, base = rig.tick, rig.state[joint]
    rig.command(start, (target[0], target[1], target[2]))
    worst = 0.0
    for _ in range(400):
        rig.step()
        t = (rig.tick - start) / rig.config.rate_hz
        model = step * second_order_step(t, info.natural_frequency, info.damping)
        worst = max(worst, abs(rig.state[joint] - base - model))
    assert worst < 0.2 * step


def test_telemetry_reports_each_joint_that_saturated_since_the_last(robot: Robot) -> None:
    # A step of 1 rad on the shoulder asks for several amperes of a 1 A drive: its bit is set while
    # the drive is at its limit, and clear once it holds. Each Telemetry's bits are the OR of the
    # controller's per-tick saturation over the ticks since the previous Telemetry.
    bench = Bench(robot, RigConfig(telemetry_ticks=5, initial_deg=(0.0, 20.0, 0.0)))
    try:
        seen: list[Telemetry] = []
        bench.host.subscribe(lambda m: seen.append(m) if isinstance(m, Telemetry) else None)
        bench.host.connect()
        bench.host.enable()
        bench.host.submit(bench.rig.tick + 30, (0.0, math.radians(20) + 1.0, 0.0), (0.0,) * 3, (0.0,) * 3)
        per_tick: dict[int, int] = {}
        for _ in range(1500):
            tick = bench.rig.tick
            bench.tick()
            per_tick[tick] = bench.rig.controller.saturated if bench.rig.enabled else 0
            bench.host.pump()
        assert any(t.saturated == 0b010 for t in seen), "the shoulder saturated"
        assert seen[-1].saturated == 0, "holding: nothing saturates"
        for before, after in itertools.pairwise(seen):
            expected = 0
            for tick in range(before.tick + 1, after.tick + 1):
                expected |= per_tick.get(tick, 0)
            assert after.saturated == expected, (after.tick, after.saturated, expected)
    finally:
        bench.close()
