"""What both roles of the session share: sequence and tick arithmetic, the device's parameters
and what it announces, and the events its log records."""

from __future__ import annotations

import enum
from collections.abc import Callable
from dataclasses import dataclass

from protocol.can_mapping import MAX_NODE_ID
from protocol.limits import Limits
from protocol.messages import (
    FAULT_TEXT,
    MAX_JOINTS,
    STREAM_FENCE,
    DeviceState,
    FaultCode,
    JointInfo,
    Setpoint,
)

SEQ_MOD = 1 << 16


class DeviceEvent(enum.IntEnum):
    """What the device's readable log records (:attr:`DeviceEndpoint.events`), with its values ``a``
    and ``b``; the C firmware's ``proto_event`` numbers them alike."""

    RAN_DRY = 1  # a: the last setpoint's seq
    FAULT = 2  # a: the fault code latched
    HELLO_BUSY = 3  # a: the refused Hello's session; b: the open session | its state << 16
    SESSION_OPENED = 4  # a: the session
    HELLO_REFUSED = 5  # a: the Hello's schema fingerprint
    FAULTS_CLEARED = 6
    STOPPED = 7  # a: the setpoints dropped


def event_text(kind: DeviceEvent, tick: int, a: int = 0, b: int = 0) -> str:
    """The log line of an event at ``tick``: ``"tick 1200: session 7 opened"``."""
    if kind is DeviceEvent.RAN_DRY:
        what = f"stream ran dry after setpoint {a}: holding"
    elif kind is DeviceEvent.FAULT:
        code = FaultCode(a)
        what = f"fault {code.name}: {FAULT_TEXT[code]}"
    elif kind is DeviceEvent.HELLO_BUSY:
        what = f"hello of session {a} refused: session {b & 0xFFFF} is {DeviceState(b >> 16).name}"
    elif kind is DeviceEvent.SESSION_OPENED:
        what = f"session {a} opened"
    elif kind is DeviceEvent.HELLO_REFUSED:
        what = f"hello refused: schema 0x{a:08x}"
    elif kind is DeviceEvent.FAULTS_CLEARED:
        what = "faults cleared"
    else:
        what = f"stop: holding, {a} setpoints dropped"
    return f"tick {tick}: {what}"


def tick_lead(target: int, tick: int) -> int:
    """How far ``target`` (a 32-bit tick, as the wire carries it) is after ``tick``, in ticks, in
    [−2³¹, 2³¹): the one comparison of a setpoint's target tick with the device's, modulo 2³²."""
    return ((target - tick + 0x8000_0000) & 0xFFFF_FFFF) - 0x8000_0000


def seq_diff(a: int, b: int) -> int:
    """Signed distance ``a − b`` of two 16-bit sequence numbers, in [−32768, 32767]."""
    return ((a - b + 0x8000) & 0xFFFF) - 0x8000


@dataclass(frozen=True, slots=True)
class DeviceConfig:
    """The device's session parameters (announced in :class:`DeviceInfo`). Times are in ticks."""

    node_id: int = 1
    joint_count: int = 3
    fifo_depth: int = 32
    control_rate_hz: int = 1000
    watchdog_ticks: int = 400
    host_timeout_ticks: int = 1000
    heartbeat_ticks: int = 100

    def __post_init__(self) -> None:
        if not 0 <= self.node_id <= MAX_NODE_ID:
            raise ValueError(f"node_id must be 0..{MAX_NODE_ID}")
        if not 1 <= self.fifo_depth < STREAM_FENCE:  # a fence must clear every window in flight
            raise ValueError(f"fifo_depth must be 1..{STREAM_FENCE - 1}")
        if not 1 <= self.joint_count <= MAX_JOINTS:
            raise ValueError(f"joint_count must be 1..{MAX_JOINTS}")
        for name in ("watchdog_ticks", "host_timeout_ticks", "heartbeat_ticks", "control_rate_hz"):
            if not 1 <= getattr(self, name) <= 0xFFFF:
                raise ValueError(f"{name} must be 1..65535")


Validator = Callable[[Setpoint], FaultCode | None]


def announced_joints(config: DeviceConfig, joint_info: JointInfo | None) -> JointInfo:
    """What a device of ``config`` announces in JointInfo: ``joint_info``, or limits no wider than
    the wire's when it has none. Raises ValueError if it describes another number of joints."""
    if joint_info is None:
        joint_info = Limits.unbounded(config.joint_count).to_joint_info()
    if len(joint_info.axis) != config.joint_count:
        raise ValueError(
            f"joint_info describes {len(joint_info.axis)} joints, the device {config.joint_count}"
        )
    return joint_info
