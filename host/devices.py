"""The controllers a comparison streams its motions to.

- :class:`VirtualController` — a controller started in-process (firmware_sim's rig) on a python-can
  ``virtual`` bus or with the serial framing on a socket pair, in lockstep: the simulation advances
  while the host waits, so a run is deterministic and faster than real time. Each motion gets a fresh
  controller at rest at the motion's start.
- :class:`LinkedController` — a controller running elsewhere (a process, a board) on a link the caller
  opened (:func:`protocol.cli.link_options.open_link`, the link options of ``armhost run``);
  motions are streamed in the device's time, each after an unmeasured move to its start, and the
  controller is handed back disabled whatever ends the run.

This is the one place where the host starts a simulated device for the user; the simulator is
imported only when a :class:`VirtualController` is made (its firmware checked) and streams.
"""

from __future__ import annotations

import itertools
import logging
import os
from abc import ABC, abstractmethod
from collections.abc import Callable
from types import TracebackType
from typing import Literal

from host.errors import StreamError
from host.streaming import FeedForward, PathSamples, move_to, stream
from host.trajectory import Trajectory
from protocol.errors import ProtocolError
from protocol.robot import Robot
from protocol.session import DeviceConfig, HostClient
from protocol.transport.base import FrameListener, Transport

__all__ = ["DEFAULT_NODE", "Controller", "FirmwareName", "LinkedController", "VirtualController"]

FirmwareName = Literal["c", "python"]  # the in-process controller's firmware (firmware_sim's names)

log = logging.getLogger(__name__)

DEFAULT_NODE = DeviceConfig().node_id  # what a controller answers as unless told otherwise
_channels = itertools.count()

Progress = Callable[[float], None]


class Controller(ABC):
    """Where motions are streamed and measured. ``link`` says what the run went over (it is
    recorded); ``realtime`` whether the device runs in its own time (an external controller) or in
    lockstep with the host; ``device_s`` the device time the streams took so far (s)."""

    link: str
    realtime: bool
    firmware: str | None = None  # which firmware ran ("c" or "python"), where the host knows it

    def __init__(self) -> None:
        self.device_s = 0.0

    @abstractmethod
    def run_path(
        self,
        trajectory: Trajectory,
        *,
        method: str,
        every: int,
        window_s: float,
        resistance_ohm: float,
        progress: Progress | None = None,
        feed_forward: FeedForward | None = None,
    ) -> PathSamples:
        """Stream ``trajectory`` (one setpoint per ``every`` samples, with ``feed_forward``'s torques:
        :func:`host.streaming.stream`), measure it over ``window_s`` from its start, and return
        everything it left behind. Raises :class:`StreamError`."""

    def close(self) -> None:  # noqa: B027 - a controller with nothing to release keeps this
        """Release the controller (idempotent)."""

    def __enter__(self) -> Controller:
        return self

    def __exit__(
        self, kind: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()


class VirtualController(Controller):
    """A fresh in-process controller for every motion, at rest at the motion's start, in lockstep.

    ``transport`` is ``"can"`` (a python-can ``virtual`` bus of its own) or ``"serial"`` (the serial
    framing over a socket pair: a cable with no latency, so that the lockstep is exact; a pty hands
    bytes over later, at a time the kernel picks). ``bus_log`` (a ``can.Logger``: ``armhost run
    --log``) sees every frame the host sends and receives on every motion's link, one log for the run;
    :meth:`close` stops it.
    ``firmware`` is the rig's (``"c"`` or ``"python"``; default: the C one where it is built), which
    :attr:`firmware` then names; raises ``SimConfigError`` (a ValueError) for one that cannot run.
    """

    realtime = False

    def __init__(
        self,
        robot: Robot,
        transport: str = "can",
        *,
        telemetry_ticks: int = 5,
        bus_log: FrameListener | None = None,
        firmware: FirmwareName | None = None,
    ) -> None:
        super().__init__()
        if transport not in ("can", "serial"):
            raise ValueError(f"transport must be 'can' or 'serial', got {transport!r}")
        from firmware_sim.firmware.native import firmware as choose  # the simulator's, checked now

        self._firmware = choose(firmware).name
        self.firmware = self._firmware
        self.robot = robot
        self.link = transport
        self.telemetry_ticks = telemetry_ticks
        self.bus_log = bus_log

    def run_path(
        self,
        trajectory: Trajectory,
        *,
        method: str,
        every: int,
        window_s: float,
        resistance_ohm: float,
        progress: Progress | None = None,
        feed_forward: FeedForward | None = None,
    ) -> PathSamples:
        import math

        from firmware_sim.rig import Rig, RigConfig  # the simulator: imported only where it is started
        from protocol.cli.link_options import DEFAULT_BAUDRATE, DEFAULT_BITRATE
        from protocol.transport import CanTransport, SerialTransport
        from protocol.transport.budget import ReceiveBudget

        start = (0.0, math.degrees(float(trajectory.q[0, 0])), math.degrees(float(trajectory.q[0, 1])))
        config = RigConfig(initial_deg=start, telemetry_ticks=self.telemetry_ticks, firmware=self._firmware)
        rate = config.rate_hz
        if self.link == "can":  # the device's side takes what a 1 Mbit/s bus carries in a tick
            channel = f"armhost-{os.getpid()}-{next(_channels)}"
            budget = ReceiveBudget.can(DEFAULT_BITRATE, rate)
            device_link: Transport = CanTransport.open(channel=channel, budget=budget)
            host_link: Transport = CanTransport.open(channel=channel)
        else:
            from protocol.transport.socketpair import socket_pair

            device_end, host_end = socket_pair()
            device_link = SerialTransport(device_end, budget=ReceiveBudget.serial(DEFAULT_BAUDRATE, rate))
            host_link = SerialTransport(host_end)
        if self.bus_log is not None:  # the host's side sees every frame of the two-node link
            host_link.attach(self.bus_log, own=False)
        try:
            rig = Rig(self.robot, device_link, config)
            rig.log_digest = False

            def clock() -> float:
                return rig.tick / config.rate_hz

            client = HostClient(
                host_link, clock=clock, idle=rig.step, reply_timeout=0.05, retries=20, device_timeout=2.0
            )
            client.connect()
            client.enable()
            samples = stream(
                client,
                trajectory,
                method=method,
                resistance_ohm=resistance_ohm,
                every=every,
                window_s=window_s,
                progress=progress,
                feed_forward=feed_forward,
            )
            self.device_s += clock()
            if rig.endpoint is not None:  # the controller's own event log, "tick N: …" lines
                samples.device_events = list(rig.endpoint.events)
            return samples
        finally:
            host_link.close()
            device_link.close()

    def close(self) -> None:
        if self.bus_log is not None:
            log_, self.bus_log = self.bus_log, None
            log_.stop()


class LinkedController(Controller):
    """A controller reached over ``transport``, in its own time. Connects on creation (clearing and
    logging faults an earlier host left latched) and enables the drive; :meth:`close` hands it back
    disabled — done, failed or interrupted — and closes the link."""

    realtime = True

    def __init__(self, transport: Transport, link: str, *, lead_s: float = 0.25) -> None:
        super().__init__()
        self.transport = transport
        self.link = link
        self.lead_s = lead_s  # the telemetered tick is stale by the link's latency
        self.client: HostClient | None = None
        self._closed = False
        self._stop_keep_alive: Callable[[], None] | None = None
        try:
            client = HostClient(transport)
            # heartbeats from a thread of their own: planning or a loaded machine must not make the
            # controller think its host lost (the host timeout is 1 s)
            self._stop_keep_alive = client.keep_alive()
            info = client.connect()
            if info.faults:
                client.clear_fault()
                log.warning("the controller had latched: %s (cleared)", info.faults.text())
            client.enable()
            self.client = client
        except BaseException:
            self.close()
            raise

    def run_path(
        self,
        trajectory: Trajectory,
        *,
        method: str,
        every: int,
        window_s: float,
        resistance_ohm: float,
        progress: Progress | None = None,
        feed_forward: FeedForward | None = None,
    ) -> PathSamples:
        client = self.client
        if client is None:
            raise StreamError("the controller link is closed")
        vmax, amax = trajectory.velocity_limit, trajectory.acceleration_limit
        target = (float(trajectory.q[0, 0]), float(trajectory.q[0, 1]))
        moved = move_to(client, target, velocity_limit=vmax, acceleration_limit=amax)
        samples = stream(
            client,
            trajectory,
            method=method,
            resistance_ohm=resistance_ohm,
            every=every,
            window_s=window_s,
            lead_s=self.lead_s,
            progress=progress,
            feed_forward=feed_forward,
        )
        first = moved.telemetry_tick[0] if moved is not None and len(moved.telemetry_tick) else None
        ticks = samples.telemetry_tick
        if len(ticks):
            begin = int(first) if first is not None else int(ticks[0])
            self.device_s += (int(ticks[-1]) - begin) / samples.rate_hz
        return samples

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            if self._stop_keep_alive is not None:
                self._stop_keep_alive()
            if self.client is not None:
                hand_back(self.client)
        finally:
            self.transport.close()


def hand_back(client: HostClient) -> None:
    """Leave a controller disabled (its brakes hold the arm), whether the run finished, failed or was
    interrupted: a host that goes quiet after this is not a lost host, and the next one finds no fault
    latched. Best effort: a link already gone gets a warning, not a second error."""
    try:
        client.disable()
    except (ProtocolError, OSError) as exc:
        log.warning("could not disable the controller: %s", exc)
