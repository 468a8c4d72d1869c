"""The device refuses setpoints that would make the arm jump or that park it far in the future,
whatever their velocity fields say, on both links (issue 16, defect 1), and a second host while one
holds it (defect 3).

The bound is derived here from the robot file and the device's announcement, in radians: a joint
may move at most ``velocity_rad_s × Δt + position tolerance`` between two setpoints (or from the
reference it holds to a stream's first), Δt their target ticks' distance. The attack that found the
defect: a jump of 2.5 rad 60 ticks ahead, velocity fields 0, was accepted and the base joint moved
at 9.8 rad/s against its 2.1 rad/s limit.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator

import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from rig_helpers import Bench

from firmware_sim.rig import RigConfig
from protocol.errors import DeviceFaultError, SessionError
from protocol.messages import Command, CommandCode, DeviceState, FaultCode, Message, Reject
from protocol.robot import Robot
from protocol.session import HostClient
from protocol.transport import CanTransport

LINKS = ("can", "serial")


class LinkedRig(Bench):
    """A :class:`Bench` connected and enabled, holding its initial pose, that keeps the Rejects."""

    def __init__(self, robot: Robot, link: str) -> None:
        super().__init__(robot, RigConfig(initial_deg=(10.0, 30.0, -20.0)), link)
        self.rejects: list[Reject] = []
        self.host.subscribe(self._seen)
        self.host.connect()
        self.host.enable()
        self.run(20)

    def _seen(self, message: Message) -> None:
        if isinstance(message, Reject):
            self.rejects.append(message)

    def run(self, ticks: int) -> None:
        for _ in range(ticks):
            self.tick()
            with contextlib.suppress(DeviceFaultError):
                self.host.pump()

    @property
    def held(self) -> tuple[float, float, float]:
        return tuple(math.radians(d) for d in self.rig.config.initial_deg)  # type: ignore[return-value]


@pytest.fixture(params=LINKS)
def bench(request: pytest.FixtureRequest, robot: Robot) -> Iterator[LinkedRig]:
    rig = LinkedRig(robot, request.param)
    yield rig
    rig.close()


def reach(robot: Robot, rig: LinkedRig, ticks: int) -> float:
    """The furthest a joint may go in ``ticks``, in radians, from the robot file and the device's
    own announcement of its tolerance."""
    info = rig.host.joint_info
    assert info is not None
    return robot.limits.velocity_rad_s * ticks / rig.rig.config.rate_hz + info.position_tolerance


def test_the_attack_that_found_it_is_refused(bench: LinkedRig) -> None:
    pose = list(bench.held)
    pose[0] += 2.5
    bench.host.submit(bench.rig.tick + 60, tuple(pose), (0.0,) * 3, (0.0,) * 3)
    bench.run(200)
    assert [(r.reason, r.seq) for r in bench.rejects] == [(FaultCode.VELOCITY_LIMIT, 0)]
    assert bench.rig.endpoint is not None
    assert bench.rig.endpoint.state is DeviceState.FAULT
    assert max(abs(v) for v in bench.rig.state[3:]) < 0.05, "the arm did not move"


def test_a_setpoint_beyond_the_horizon_is_refused_and_the_device_does_not_wait_for_it(
    bench: LinkedRig,
) -> None:
    bench.host.submit(bench.rig.tick + 2**31 - 1, bench.held, (0.0,) * 3, (0.0,) * 3)
    bench.run(100)
    assert [r.reason for r in bench.rejects] == [FaultCode.BAD_SETPOINT]
    assert bench.rig.endpoint is not None
    assert bench.rig.endpoint.state is DeviceState.FAULT, "not left STREAMING towards 2^31 ticks"


@pytest.mark.parametrize("link", LINKS)
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    joint=st.integers(0, 2),
    lead=st.integers(5, 400),
    share=st.one_of(st.floats(0.0, 0.8), st.floats(1.25, 20.0)),
    sign=st.sampled_from((-1.0, 1.0)),
    second=st.booleans(),
)
def test_implied_speed_decides_whatever_the_velocity_field_says(
    robot: Robot, link: str, joint: int, lead: int, share: float, sign: float, second: bool
) -> None:
    # A jump of ``share`` of the reach on one joint, from the held pose (a stream's first setpoint)
    # or from a first setpoint that repeats the held pose (the stream's previous): accepted well
    # below the bound, refused well above it, velocity fields 0 either way.
    bench = LinkedRig(robot, link)
    try:
        start = bench.rig.tick + 30
        before = bench.held
        if second:
            bench.host.submit(start, before, (0.0,) * 3, (0.0,) * 3)
        pose = list(before)
        pose[joint] += sign * share * reach(robot, bench, lead)
        lim = robot.limits
        lo, hi = map(math.radians, (lim.theta0_deg, lim.theta1_deg, lim.theta2_deg)[joint])
        assume(lo <= pose[joint] <= hi)  # beyond a position limit: another rule; not this test's
        bench.host.submit((start if second else bench.rig.tick) + lead, tuple(pose), (0.0,) * 3, (0.0,) * 3)
        bench.run(5)
        refused = [(r.reason, r.seq) for r in bench.rejects]
        if share < 1.0:
            assert refused == []
            assert bench.rig.endpoint is not None
            assert len(bench.rig.endpoint.fifo) == (2 if second else 1), "accepted, not merely unanswered"
        else:
            assert refused == [(FaultCode.VELOCITY_LIMIT, 1 if second else 0)]
    finally:
        bench.close()


def test_a_second_host_is_refused_while_the_first_holds_the_controller(robot: Robot) -> None:
    # Two hosts on one CAN bus (issue 16, defect 3): the second one's Hello is answered with the
    # open session's number and changes nothing; it fails with one clear error; the first streams on.
    first = LinkedRig(robot, "can")
    second_link = CanTransport.open(channel=first.channel)
    try:
        second = HostClient(
            second_link, clock=first.clock, idle=first.tick, reply_timeout=0.02, retries=3, device_timeout=5.0
        )
        start = first.rig.tick + 30
        for k in range(20):  # a slow ramp on the base joint, inside every limit
            first.host.submit(start + 10 * k, (0.175 + 0.001 * k, 0.524, -0.349), (0.1, 0.0, 0.0), (0.0,) * 3)
        with pytest.raises(SessionError, match="another host's session"):
            second.connect()
        first.run(300)
        assert first.host.applied == 20 and first.rejects == []
        assert first.rig.endpoint is not None and first.rig.endpoint.session == first.host.session
    finally:
        second_link.close()
        first.close()


def test_a_host_that_sees_another_host_command_the_controller_fails(robot: Robot) -> None:
    first = LinkedRig(robot, "can")
    other = CanTransport.open(channel=first.channel)
    try:
        other.send(Command(CommandCode.STOP, 9))  # a host that never said Hello

        def ticks() -> None:
            for _ in range(20):
                first.tick()
                first.host.pump()

        with pytest.raises(SessionError, match="another host is sending Commands"):
            ticks()
    finally:
        other.close()
        first.close()
