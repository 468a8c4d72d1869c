"""The rig: compiled hardware equals the Python model, runs are bit-identical, energy balances,
the analyzer is within its accuracy, the firmware tracks the paper's path and holds when the
stream stops."""

from __future__ import annotations

import inspect
import itertools
import math
from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rig_helpers import Bench, smoothed_trajectory, tracking_error
from test_motor import law_torque, smoothed_law_torque, winding_current

from firmware_sim.firmware.constants import build_constants
from firmware_sim.hardware import tick_python
from firmware_sim.rig import Pacer, Rig, RigConfig, run_realtime
from host.grid import Grid
from host.planning import plan
from host.powermap import power_map
from protocol.messages import VELOCITY, DeviceState, FaultCode, FaultFlags, Setpoint, Telemetry
from protocol.robot import Robot

State = tuple[float, float, float, float, float, float]
Duty = tuple[float, float, float]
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


def cosine_move(robot: Robot, start_deg: tuple[float, float], goal_deg: tuple[float, float],
                substeps: int = 4) -> tuple[Rig, list[tuple[State, Duty]]]:  # fmt: skip
    """A rest-to-rest move of θ1, θ2 in 0.6 s with a cosine velocity profile, commanded directly and
    run in lockstep (0.1 s of holding before, 0.2 s after); returns the rig and, for every tick, the
    state and the latched duties its hardware step started from."""
    rig = Rig(robot, None, RigConfig(initial_deg=(0.0, *start_deg), substeps=substeps))
    seconds, hold_ticks = 0.6, 200
    rig.enable()
    n = round(seconds * rig.config.rate_hz)
    span = [math.radians(g - s) for s, g in zip(start_deg, goal_deg, strict=True)]
    for k in range(1, n + 1):
        x = 0.5 - 0.5 * math.cos(math.pi * k / n)
        w = 0.5 * math.pi / seconds * math.sin(math.pi * k / n)
        rig.command(100 + k, (0.0, *(math.radians(s) + d * x for s, d in zip(start_deg, span, strict=True))),
                    (0.0, span[0] * w, span[1] * w))  # fmt: skip
    ticks: list[tuple[State, Duty]] = []
    for _ in range(100 + n + hold_ticks):
        ticks.append((rig.state, rig.duty_latched))
        rig.step()
    return rig, ticks


@dataclass
class Integrals:
    """Energies (J) integrated by the test itself from the electrical equation and the gearbox law
    (``test_motor``: smoothed as the integrator applies it, and the unsmoothed law of power flow)."""

    supply: float = 0.0
    copper: float = 0.0
    shaft: float = 0.0
    gearbox_loss: float = 0.0
    gearbox_loss_unsmoothed: float = 0.0
    back_driven_shaft: float = 0.0  # ∫ min(0, shaft power) per joint: power flowing back


def integrate_independently(rig: Rig, ticks: list[tuple[State, Duty]]) -> Integrals:
    """Trapezoidal integrals over the plant's own steps: each tick's four steps are replayed from the
    state and duties it started with (the replay must land on the rig's next state, bit for bit),
    and the powers at every step are computed here, from the actuator's constants alone."""
    a, dt, out = rig.actuator, rig.dt, Integrals()
    eps = rig.plant.p.coulomb_speed

    def powers(s: State, duty: Duty) -> tuple[float, ...]:
        supply, copper, shaft, loss, sharp, back = a.quiescent_a * a.supply_v, 0.0, 0.0, 0.0, 0.0, 0.0
        for d, w in zip(duty, s[3:], strict=True):
            i = winding_current(a, d, w)
            p_shaft = a.back_emf_v_s_per_rad * a.gear_ratio * w * i
            supply += d * i * a.supply_v
            copper += i * i * a.resistance_ohm
            shaft += p_shaft
            loss += p_shaft - smoothed_law_torque(a, i, w, eps) * w
            sharp += p_shaft - law_torque(a, i, w) * w
            back += min(0.0, p_shaft)
        return supply, copper, shaft, loss, sharp, back

    for k, (state, duty) in enumerate(ticks):
        before = powers(state, duty)
        for _ in range(rig.config.substeps):
            state = rig.hardware.tick(state, duty, 1, dt).state
            after = powers(state, duty)
            out.supply += 0.5 * (before[0] + after[0]) * dt
            out.copper += 0.5 * (before[1] + after[1]) * dt
            out.shaft += 0.5 * (before[2] + after[2]) * dt
            out.gearbox_loss += 0.5 * (before[3] + after[3]) * dt
            out.gearbox_loss_unsmoothed += 0.5 * (before[4] + after[4]) * dt
            out.back_driven_shaft += 0.5 * (before[5] + after[5]) * dt
            before = after
        assert state == (ticks[k + 1][0] if k + 1 < len(ticks) else rig.state)
    return out


@pytest.mark.parametrize(
    ("start", "goal"),
    [((90.0, 0.0), (0.0, 0.0)), ((45.0, 45.0), (45.0, -45.0)), ((10.0, 20.0), (50.0, -40.0))],
    ids=["lowering θ1", "lowering θ2", "θ1 up, θ2 down"],
)
def test_energy_balances_with_the_gearbox_losing_the_way_power_flows(
    robot: Robot, start: tuple[float, float], goal: tuple[float, float]
) -> None:
    """On the rig in lockstep: (1) what the supply gave the motors is copper loss plus shaft power;
    (2) shaft power less the gearbox's loss, the loss computed here by the law (1 − η of the shaft
    power driving, 1/η − 1 of it back-driven), is what the integrator delivered to the joints; (3)
    that joint work went into the arm's kinetic and potential energy and friction (the plant's own
    energy function). Each to integration accuracy: (1) and (2) are evaluated here at the rig's own
    plant steps, so they agree to rounding; (3) compares the trapezoid rule over 250 µs steps with
    the RK4 state, and its residual (a few 1e-6 of the supply energy, mostly where a joint's velocity
    dithers through the law's smoothing band while it holds) is shown to be integration error: it
    shrinks like the step squared.

    Sensitive to the law (the mutation argument): a gearbox applying η both ways, as the model used
    to, keeps (1) and (3) — both hold for any torque law the integrator and its energy accounting
    share — but gives joint work η·∫shaft, off from (2) by (1/η − η)·|∫ back-driven shaft power|.
    The moves lower the arm, so that difference is asserted to be many thousand times (2)'s
    tolerance: the old law fails (2). (Checked by hand once: the old τ = N·η·kt·i in the kernel and
    the reference fails all three cases.)
    """
    rig, ticks = cosine_move(robot, start, goal)
    ke0, pe0 = rig.plant.energy(ticks[0][0])
    ke1, pe1 = rig.plant.energy(rig.state)
    e, a = rig.energy, rig.actuator
    ours = integrate_independently(rig, ticks)
    seconds = rig.tick / rig.config.rate_hz
    quiescent = a.supply_v * a.quiescent_a * seconds
    # (1) electrical, and the rig's integrals equal the ones computed here
    assert e.supply - quiescent == pytest.approx(e.copper + e.shaft, rel=1e-9)
    assert (e.supply, e.copper, e.shaft) == pytest.approx((ours.supply, ours.copper, ours.shaft), rel=1e-9)
    # (2) the gearbox: shaft − the law's loss = joint work; the loss is positive, and the law's
    # smoothing next to rest (firmware_sim.motor) changes it by a small fraction
    tolerance = 1e-9 * e.supply
    assert e.shaft - ours.gearbox_loss == pytest.approx(e.joint, abs=tolerance)
    assert ours.gearbox_loss > 0
    assert ours.gearbox_loss == pytest.approx(ours.gearbox_loss_unsmoothed, rel=1e-2)
    old_law_error = (1 / a.efficiency - a.efficiency) * abs(ours.back_driven_shaft)
    assert old_law_error > 1e6 * tolerance
    # (3) mechanical: work at the joints went into the arm's energy and friction
    residual = e.joint - ((ke1 + pe1) - (ke0 + pe0) + e.friction)
    assert abs(residual) <= 1e-5 * e.supply
    fine, _ = cosine_move(robot, start, goal, substeps=40)
    ke2, pe2 = fine.plant.energy(fine.state)
    fine_residual = fine.energy.joint - ((ke2 + pe2) - (ke0 + pe0) + fine.energy.friction)
    assert abs(fine_residual) <= abs(residual) / 30  # ∝ h²: 100× for 10× finer steps


def test_analyzer_within_its_accuracy(robot: Robot) -> None:
    rig = scripted_move(robot)
    readings = rig.analyzer.readings
    assert len(readings) == round(rig.tick / rig.config.rate_hz / rig.config.analyzer.update_interval_s)
    assert_analyzer_agrees(rig)
    assert readings[-1].energy_pos_j >= readings[-1].energy_j and readings[-1].energy_neg_j <= 0


@pytest.mark.parametrize(("times_range", "clipped"), [(3.2, False), (3.4, True)])
def test_analyzer_measures_peaks_to_its_crest_factor(times_range: float, clipped: bool) -> None:
    """The WT3000 at crest factor 3 measures an input up to 3.3 × its range (IM 760301-01E §4):
    within it the reading is exact to the stated accuracy, beyond it the samples clip and the
    interval is flagged over range."""
    from firmware_sim.analyzer import AnalyzerConfig, PowerAnalyzer

    meter = PowerAnalyzer(
        AnalyzerConfig(sample_rate_hz=1000, update_interval_s=0.01, current_range=0.05, auto_range=False)
    )
    amps = 0.05 * times_range
    (reading,) = [r for r in (meter.sample(5.0, amps) for _ in range(10)) if r is not None]
    assert reading.over_range is clipped
    if clipped:
        assert reading.power_w == pytest.approx(5.0 * 0.05 * 3.3, rel=1e-3)  # the span, not the input
    else:
        assert reading.power_w == pytest.approx(5.0 * amps, abs=meter.accuracy(5.0 * amps) + 1e-4)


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
    # A torque feed-forward of 0.3 N·m on the shoulder (ten times its holding torque), at the held
    # pose, asks for more than the drive gives: its bit is set while the drive is at its limit, and
    # clear once the stream has ended and it holds. Each Telemetry's bits are the OR of the
    # controller's per-tick saturation over the ticks since the previous Telemetry.
    bench = Bench(robot, RigConfig(telemetry_ticks=5, initial_deg=(0.0, 20.0, 0.0)))
    try:
        seen: list[Telemetry] = []
        bench.host.subscribe(lambda m: seen.append(m) if isinstance(m, Telemetry) else None)
        bench.host.connect()
        bench.host.enable()
        pose = (0.0, math.radians(20), 0.0)
        for k in range(1, 6):
            bench.host.submit(bench.rig.tick + 20 * k, pose, (0.0,) * 3, (0.0, 0.3, 0.0))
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


def trapezoid(distance: float, vmax: float, amax: float, rate: int) -> tuple[np.ndarray, np.ndarray]:
    """Position and velocity, per tick, of a rest-to-rest trapezoidal move of ``distance`` (rad)."""
    ramp = vmax / amax
    cruise = abs(distance) / vmax - ramp
    total = 2 * ramp + cruise
    t = np.arange(round(total * rate) + 1) / rate
    v = np.minimum.reduce([amax * t, np.full_like(t, vmax), amax * (total - t)]).clip(0.0)
    q = np.concatenate([[0.0], np.cumsum((v[1:] + v[:-1]) / 2) / rate])
    q *= distance / q[-1]
    return q, v * np.sign(distance)


@pytest.mark.parametrize("joint", [1, 2])
def test_the_tracking_bound_protocol_md_states_holds_for_a_trapezoid(robot: Robot, joint: int) -> None:
    # docs/PROTOCOL.md, "Tracking bound": a_max/ωn² + v_max·(latency + 1)/rate + position tolerance,
    # from JointInfo alone, for a host that streams what it likes within the velocity limit. A
    # doc-only client's ±60° move lagged 2.7-3.7 mrad against the 2.0 mrad the document once stated
    # without friction; here a trapezoid (acceleration steps of 20 rad/s², no smoothing).
    initial = (0.0, 45.0, -60.0) if joint == 2 else (0.0, 30.0, 0.0)
    bench = Bench(robot, RigConfig(initial_deg=initial, telemetry_ticks=1))
    try:
        seen: list[Telemetry] = []
        bench.host.subscribe(lambda m: seen.append(m) if isinstance(m, Telemetry) else None)
        bench.host.connect()
        bench.host.enable()
        info = bench.host.joint_info
        assert info is not None
        vmax, amax, rate = robot.limits.velocity_rad_s, 20.0, bench.config.rate_hz
        q, v = trapezoid(math.radians(120.0 if joint == 2 else 60.0), vmax, amax, rate)
        pose = np.radians(initial)
        start = bench.rig.tick + 30
        ticks = np.arange(0, len(q), 10)
        for k in ticks:
            position = pose.copy()
            position[joint] += q[k]
            velocity = np.zeros(3)
            velocity[joint] = v[k]
            bench.host.submit(start + int(k), tuple(position), tuple(velocity), (0.0,) * 3)
        for _ in range(len(q) + 400):
            bench.tick()
            bench.host.pump()
        reference = pose[joint] + np.interp([t.tick - start for t in seen], ticks, q[ticks])
        error = max(abs(t.position[joint] - r) for t, r in zip(seen, reference, strict=True))
        bound = (
            amax / info.natural_frequency**2
            + vmax * (info.latency_ticks + 1) / rate
            + info.position_tolerance
        )
        print(f"joint {joint}: largest error {error * 1e3:.2f} mrad, bound {bound * 1e3:.2f} mrad")
        assert error <= bound, (error, bound)
        assert bench.host.applied == len(ticks)
    finally:
        bench.close()


@pytest.mark.parametrize("firmware", ["python", "c"])
def test_the_reported_control_rate_is_the_rate_the_rig_ticks_at(robot: Robot, firmware: str) -> None:
    """RigConfig(rate_hz=500) ticked at 500 Hz and told the host 1000 Hz (DeviceConfig's own default),
    from which the host computes its stream's lag: the device now reports the rig's rate."""
    from firmware_sim.firmware.native import BUILT

    if firmware == "c" and not BUILT:
        pytest.skip("the C firmware is not built")
    bench = Bench(robot, RigConfig(rate_hz=500, firmware=firmware))  # type: ignore[arg-type]
    try:
        info = bench.host.connect()
        assert info.control_rate_hz == 500 == bench.rig.config.device.control_rate_hz
        assert bench.rig.k.rate_hz == 500
    finally:
        bench.close()
