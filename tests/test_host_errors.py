"""The host's error tree: one tree, drawn as it is, and streaming that wraps link failures but not bugs."""

from __future__ import annotations

import inspect
import re
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import pytest

import host.errors
from firmware_sim.rig import Rig, RigConfig
from host.errors import HostError, StreamError
from host.recording import RecordingError
from host.streaming import stream
from host.trajectory import Trajectory, TrajectoryError, from_path
from protocol.robot import Robot
from protocol.session import HostClient
from protocol.transport import CanTransport


def host_error_classes() -> dict[str, type[BaseException]]:
    return {
        name: cls
        for name, cls in vars(host.errors).items()
        if inspect.isclass(cls) and issubclass(cls, HostError)
    }


def test_the_drawn_tree_is_the_tree() -> None:
    """Every class in host/errors.py is drawn in its docstring under its parent, with ``(also …)``
    exactly when it has a second base; and the modules that raise them re-export the same classes."""
    doc = host.errors.__doc__ or ""
    # a node is a name after the drawing characters only; its column gives its depth
    drawn = re.findall(r"^([ │├└─]*)(\w+Error)( \(also (\w+)\))?", doc, re.M)
    assert drawn, doc
    parents: dict[str, str] = {}
    stack: list[tuple[int, str]] = []
    for indent, name, _, _ in drawn:
        depth = len(indent)
        while stack and stack[-1][0] >= depth:
            stack.pop()
        if stack:
            parents[name] = stack[-1][1]
        stack.append((depth, name))
    classes = host_error_classes()
    assert {name for _, name, _, _ in drawn} == set(classes)
    for _, name, _, also in drawn:
        bases = classes[name].__bases__
        if name == "HostError":
            continue
        assert bases[0].__name__ == parents[name], name
        assert [b.__name__ for b in bases[1:]] == ([also] if also else []), name
    assert TrajectoryError is host.errors.TrajectoryError and RecordingError is host.errors.RecordingError


@dataclass
class Lockstep:
    client: HostClient
    rig: Rig
    running: list[bool]


@pytest.fixture
def lockstep(robot: Robot) -> Iterator[Lockstep]:
    """A connected, enabled client whose device ticks only while ``running[0]``; its clock runs
    regardless, so that a silent device times out."""
    device = CanTransport.open(channel="host-errors")
    host_link = CanTransport.open(channel="host-errors")
    rig = Rig(robot, device, RigConfig(telemetry_ticks=5))
    running = [True]
    now = [0.0]

    def idle() -> None:
        if running[0]:
            rig.step()
        now[0] += 1e-3

    client = HostClient(
        host_link, clock=lambda: now[0], idle=idle, reply_timeout=0.05, retries=20, device_timeout=0.5
    )
    try:
        client.connect()
        client.enable()
        yield Lockstep(client, rig, running)
    finally:
        host_link.close()
        device.close()


def short_trajectory() -> Trajectory:
    return from_path(np.radians([[0, 0], [1, 0], [2, 0]]), velocity_limit=2.1, acceleration_limit=20.0)


def test_a_silent_device_is_a_stream_error(lockstep: Lockstep) -> None:
    lockstep.running[0] = False
    with pytest.raises(StreamError, match="linear: streaming failed: "):
        stream(lockstep.client, short_trajectory(), method="linear", resistance_ohm=1.0)


def test_a_bug_is_not_dressed_up_as_a_stream_error(lockstep: Lockstep) -> None:
    def broken_progress(fraction: float) -> None:
        raise ZeroDivisionError("a bug in the caller")

    with pytest.raises(ZeroDivisionError, match="a bug in the caller"):
        stream(
            lockstep.client,
            short_trajectory(),
            method="linear",
            resistance_ohm=1.0,
            progress=broken_progress,
        )
