"""Shared by the rig tests: a lockstep host + rig on a virtual bus, and a simple smoothed
trajectory from a grid path (a moving average of the constant-velocity path; it never exceeds the
velocity limit). The real trajectory generator belongs to the host (issue 5)."""

from __future__ import annotations

import itertools
import math
import os
from dataclasses import dataclass, field

import numpy as np
from session_harness import ManualClock

from firmware_sim.rig import Rig, RigConfig
from protocol.robot import Robot
from protocol.session import HostClient
from protocol.transport import CanTransport, SerialTransport
from protocol.transport.base import Transport
from protocol.transport.socketpair import socket_pair

_channels = itertools.count()


def smoothed_trajectory(
    path_rad: np.ndarray, vmax: float, rate: int, window_s: float = 0.04, lead_s: float = 0.05
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t, q, q̇) sampled at ``rate``: the grid path at ``vmax`` per move, moving-averaged."""
    step = float(np.max(np.abs(np.diff(path_rad, axis=0)))) if len(path_rad) > 1 else 0.0
    move_s = step / vmax
    t_path = np.arange(len(path_rad)) * move_s
    n_lead = round(lead_s * rate)
    t = np.arange(-n_lead, round(t_path[-1] * rate) + n_lead + 1) / rate
    q = np.stack([np.interp(t, t_path, path_rad[:, j]) for j in range(path_rad.shape[1])], axis=1)
    width = max(1, round(window_s * rate))
    kernel = np.ones(width) / width
    padded = np.concatenate([np.repeat(q[:1], width, 0), q, np.repeat(q[-1:], width, 0)])
    smooth = np.stack([np.convolve(padded[:, j], kernel, mode="same") for j in range(q.shape[1])], 1)
    smooth = smooth[width:-width]
    qd = np.gradient(smooth, 1.0 / rate, axis=0)
    return t - t[0], smooth, qd


@dataclass
class Bench:
    """A rig and a host in lockstep over a real link: ``link`` "can" (a python-can virtual bus of its
    own, on :attr:`channel`) or "serial" (the serial framing over a socket pair: in lockstep the
    device reads every byte at the tick it was written, which a pty does not promise)."""

    robot: Robot
    config: RigConfig = field(default_factory=RigConfig)
    link: str = "can"

    def __post_init__(self) -> None:
        self.channel = f"rig-{os.getpid()}-{next(_channels)}"
        self.device_link: Transport
        self.host_link: Transport
        if self.link == "can":
            self.device_link = CanTransport.open(channel=self.channel)
            self.host_link = CanTransport.open(channel=self.channel)
        else:
            device_end, host_end = socket_pair()
            self.device_link = SerialTransport(device_end)
            self.host_link = SerialTransport(host_end)
        self.rig = Rig(self.robot, self.device_link, self.config)
        self.clock = ManualClock()
        self.host = HostClient(
            self.host_link,
            clock=self.clock,
            idle=self.tick,
            reply_timeout=0.05,
            retries=20,
            device_timeout=5.0,
        )
        self.truth: list[tuple[float, ...]] = []

    def tick(self) -> None:
        self.rig.step()
        self.truth.append(self.rig.state)
        self.clock.now += 1.0 / self.config.rate_hz

    def stream(self, t: np.ndarray, q: np.ndarray, qd: np.ndarray, every: int = 10) -> int:
        """Stream 3-joint setpoints (θ0 = 0) every ``every`` ticks; returns the start tick."""
        start = self.rig.tick + 20
        rate = self.config.rate_hz
        for k in range(0, len(t), every):
            tick = start + round(t[k] * rate)
            self.host.submit(
                tick,
                (0.0, float(q[k, 0]), float(q[k, 1])),
                (0.0, float(qd[k, 0]), float(qd[k, 1])),
                (0.0, 0.0, 0.0),
            )
        return start

    def close(self) -> None:
        self.host_link.close()
        self.device_link.close()


def tracking_error(
    truth: list[tuple[float, ...]], first_tick: int, t: np.ndarray, q: np.ndarray, rate: int
) -> float:
    """Max |planned − executed| over both arm joints while the trajectory runs (rad)."""
    worst = 0.0
    for k in range(len(t)):
        index = first_tick + round(t[k] * rate)
        if index >= len(truth):
            break
        s = truth[index]
        worst = max(worst, abs(s[1] - q[k, 0]), abs(s[2] - q[k, 1]))
    return worst


def rad(deg: float) -> float:
    return math.radians(deg)
