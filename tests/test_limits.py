"""Joint limits that survive quantisation (protocol.limits, the device's validator, JointInfo): a
setpoint at a limit is accepted and a hair beyond is not, the host's copy of the rule is the
device's, and every pose a device holding at a limit reports is one it accepts back."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rig_helpers import Bench

from firmware_sim.firmware.constants import holding_tolerance
from firmware_sim.rig import Rig, RigConfig
from protocol.limits import Limits, counts_outward
from protocol.messages import ANGLE, VELOCITY, FaultCode, JointAxis, JointInfo, Setpoint, Telemetry
from protocol.robot import Robot

PRESETS = ["micro-gearmotor", "sts3215"]
COUNT = ANGLE.scale  # one wire count, 1 µrad


def joint_limits(robot: Robot) -> list[tuple[float, float]]:
    lim = robot.limits
    return [(math.radians(a), math.radians(b)) for a, b in (lim.theta0_deg, lim.theta1_deg, lim.theta2_deg)]


def setpoint(position: tuple[float, ...], velocity: tuple[float, ...] = (0.0, 0.0, 0.0)) -> Setpoint:
    return Setpoint(0, 0, position, velocity, (0.0,) * 3)


def test_limits_are_whole_counts_rounded_outward() -> None:
    assert counts_outward(-math.pi, math.pi, ANGLE.scale) == (-3141593, 3141593)  # π = 3.14159265…
    assert counts_outward(0.0, math.pi / 2, ANGLE.scale) == (0, 1570797)  # π/2 = 1.57079632…
    assert counts_outward(-1e-7, 1e-7, ANGLE.scale) == (-1, 1)
    limits = Limits.from_radians([(0.0, 1.0)], 2.1, 0.004)
    assert (limits.position_min, limits.position_max) == ((0,), (1000000,))
    assert (limits.tolerance, limits.velocity) == (4000, 2100)
    assert Limits.from_radians([(0.0, 1.0)], 2.1236).velocity == 2124
    with pytest.raises(ValueError, match="not a range"):
        Limits.from_radians([(1.0, 0.0)], 2.1)
    with pytest.raises(ValueError, match="not a non-negative number"):
        Limits.from_radians([(0.0, 1.0)], -1.0)


@pytest.mark.parametrize("preset", PRESETS)
def test_a_setpoint_at_a_limit_is_accepted_and_a_hair_beyond_is_not(robot: Robot, preset: str) -> None:
    # The robot file's limits in radians, exactly as a host computes them (math.radians(180) is the
    # double nearest π, which the wire rounds up to 3141593 µrad): accepted. Beyond the tolerance
    # by one wire count: refused.
    rig = Rig(robot, None, actuator=robot.preset(preset))
    tolerance = rig.limits.tolerance_rad
    wn = 2 * math.pi * RigConfig().natural_frequency_hz
    assert tolerance == pytest.approx(holding_tolerance(robot, robot.preset(preset), wn), abs=COUNT)
    inside = [0.0, 1.0, 0.5]
    for j, (lo, hi) in enumerate(joint_limits(robot)):
        for edge, outward in ((lo, -1.0), (hi, 1.0)):
            pose = list(inside)
            for x in (edge, edge + outward * tolerance):
                pose[j] = x
                assert rig._validate(setpoint(tuple(pose))) is None, (j, x)
            pose[j] = edge + outward * (tolerance + 1.5 * COUNT)
            assert rig._validate(setpoint(tuple(pose))) is FaultCode.POSITION_LIMIT, (j, pose[j])
    for x in (0.0, math.pi, -math.pi, math.radians(180), -math.radians(180)):
        assert rig._validate(setpoint((x, min(max(x, 0.0), math.pi), x))) is None
    vmax = robot.limits.velocity_rad_s
    for j in range(3):
        for sign in (1.0, -1.0):
            v = [0.0, 0.0, 0.0]
            v[j] = sign * vmax
            assert rig._validate(setpoint(tuple(inside), tuple(v))) is None
            v[j] = sign * (vmax + VELOCITY.scale)  # one wire count over
            assert rig._validate(setpoint(tuple(inside), tuple(v))) is FaultCode.VELOCITY_LIMIT


def test_the_host_learns_the_devices_limits_at_connect(robot: Robot) -> None:
    bench = Bench(robot)
    try:
        bench.host.connect()
        info, limits = bench.host.joint_info, bench.host.limits
        assert info is not None and limits == bench.rig.limits  # exactly the device's counts
        assert info.axis == (JointAxis.BASE_YAW, JointAxis.SHOULDER, JointAxis.ELBOW)
        assert limits.position_range_rad[1] == (0.0, 3.141593)
        assert info.velocity_limit == robot.limits.velocity_rad_s
        wn = 2 * math.pi * RigConfig().natural_frequency_hz
        assert info.natural_frequency == pytest.approx(wn, abs=1e-3)
        assert info.damping == pytest.approx(RigConfig().damping, abs=1e-3) and info.latency_ticks == 1
    finally:
        bench.close()


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.floats(-4.0, 4.0), min_size=3, max_size=3),
    st.lists(st.floats(-2.5, 2.5), min_size=3, max_size=3),
)
def test_host_and_device_judge_alike_and_a_clamped_pose_always_passes(
    robot: Robot, position: list[float], velocity: list[float]
) -> None:
    rig = Rig(robot, None)
    host = Limits.from_joint_info(JointInfo.decode(rig.joint_info().encode()))  # as it travels
    assert host == rig.limits
    assert host.check(position, velocity) is rig._validate(setpoint(tuple(position), tuple(velocity)))
    assert host.check(host.clamp(position), host.clamp_velocity(velocity)) is None


def held_at_limit_poses(rig: Rig, joint: int, target: float, ticks: int) -> list[tuple[float, ...]]:
    """Move ``joint`` of an enabled rig to ``target`` (at rest there) and hold; every pose the rig's
    telemetry reports meanwhile, as it decodes on the host."""
    start = rig.controller.position[joint] / 2**28
    pose = [rig.controller.position[j] / 2**28 for j in range(3)]
    steps = 100
    for k in range(1, steps + 1):
        s = 0.5 - 0.5 * math.cos(math.pi * k / steps)
        pose[joint] = start + (target - start) * s
        rig.command(rig.tick + 2 * k, (pose[0], pose[1], pose[2]))
    reported = []
    for _ in range(ticks):
        rig.step()
        if rig.tick % 5 == 0:
            reported.append(Telemetry.decode(rig.telemetry().encode()).position)
    return reported


EDGES = [(0, 0), (0, 1), (1, 0), (1, 1), (2, 0), (2, 1)]  # (joint, low or high limit)


@settings(max_examples=30, deadline=None)
@given(
    preset=st.sampled_from(PRESETS),
    edge=st.sampled_from(EDGES),
    inset_deg=st.floats(0.0, 3.0),
    others=st.sampled_from([(0.0, 45.0, 30.0), (30.0, 90.0, -60.0), (-90.0, 10.0, 170.0)]),
    settle=st.integers(300, 900),
)
def test_a_device_holding_at_a_limit_reports_poses_it_accepts(
    robot: Robot, preset: str, edge: tuple[int, int], inset_deg: float, others: tuple[float, float, float],
    settle: int,
) -> None:  # fmt: skip
    joint, side = edge
    lim = robot.limits
    limit_deg = (lim.theta0_deg, lim.theta1_deg, lim.theta2_deg)[joint][side]
    start = list(others)
    start[joint] = limit_deg + (inset_deg if side == 0 else -inset_deg)
    config = RigConfig(initial_deg=(start[0], start[1], start[2]))
    rig = Rig(robot, None, config, actuator=robot.preset(preset))
    rig.enable()
    poses = held_at_limit_poses(rig, joint, math.radians(limit_deg), 200 + settle)
    assert poses
    for pose in poses:
        assert rig.limits.check(pose, (0.0, 0.0, 0.0)) is None, (pose, rig.limits)


@pytest.mark.parametrize("preset", PRESETS)
def test_a_host_may_start_from_the_pose_the_device_reports_at_zero(robot: Robot, preset: str) -> None:
    # Power-up at (0°, 0°, 0°), enable, hold: the shoulder sags below 0° (the brakes release a tick
    # before the first duty acts, friction slows the recovery, and the encoder reads floor()), and
    # the host's first setpoint is the reported pose itself.
    bench = Bench(robot, RigConfig(telemetry_ticks=5))
    bench.rig = Rig(robot, bench.device_link, bench.config, actuator=robot.preset(preset))
    try:
        seen: list[Telemetry] = []
        bench.host.subscribe(lambda m: seen.append(m) if isinstance(m, Telemetry) else None)
        bench.host.connect()
        bench.host.enable()
        bench.host.wait_until(lambda: bench.rig.tick > 300, timeout=5.0)
        lowest = min(t.position[1] for t in seen if t.tick > 10)
        here = seen[-1].position
        for k in range(20):
            bench.host.submit(bench.rig.tick + 20 + 5 * k, here, (0.0,) * 3, (0.0,) * 3)
        bench.host.wait_until(lambda: bench.host.stream_ends == 1, timeout=5.0)
        assert bench.host.applied == 20 and bench.host.fault is None
        print(f"{preset}: lowest reported θ1 {lowest:.3g} rad")
    finally:
        bench.close()
