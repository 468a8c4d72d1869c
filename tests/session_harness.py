"""A lockstep harness: host client and device endpoint in one thread on any pair of transports.

One call to :meth:`Lockstep.tick` is one control period: the device services its link and takes
what is due, and the host's clock advances by the period. Nothing reads the wall clock.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from protocol.messages import Setpoint
from protocol.session import DeviceConfig, DeviceEndpoint, HostClient, Validator
from protocol.transport.base import Transport


@dataclass
class ManualClock:
    now: float = 0.0

    def __call__(self) -> float:
        return self.now


@dataclass
class Lockstep:
    host_link: Transport
    device_link: Transport
    config: DeviceConfig = field(default_factory=DeviceConfig)
    validate: Validator | None = None
    clock: ManualClock = field(default_factory=ManualClock)
    applied: list[Setpoint] = field(default_factory=list)
    now: int = 0

    def __post_init__(self) -> None:
        self.device = DeviceEndpoint(self.device_link, self.config, self.validate)
        self.host = HostClient(
            self.host_link,
            clock=self.clock,
            idle=self.tick,
            retransmit_timeout=0.02,
            heartbeat_period=0.05,
            reply_timeout=0.05,
            device_timeout=5.0,
            # The stateful tests' fault plans break up to half of all CAN frames (dropped, destroyed,
            # reordered or delayed), and the handshake's answers span nine segmented frames: only
            # about one Hello in 70 gets both through, so the host must be patient.
            retries=400,
        )

    def tick(self) -> None:
        self.device.service(self.now)
        self.applied.extend(self.device.take_due(self.now))
        self.now += 1
        self.clock.now += 1.0 / self.config.control_rate_hz

    def run(self, ticks: int, pump: bool = True) -> None:
        for _ in range(ticks):
            self.tick()
            if pump:
                self.host.pump()
