"""Protocol benchmark: codec throughput and sustained setpoint streaming, with the physical limit
of each link printed beside our figure.

    python bench/bench_protocol.py [--seconds S] [--json]

Streaming runs host client and device endpoint in one process, in lockstep (host pump, device
service and take, repeat): every setpoint crosses the link, is acknowledged and credited, with
nothing skipped. The virtual bus and the pty carry bytes far faster than real wires, so the link
limits below are what a real 1 Mbit/s CAN bus or 1 Mbaud UART would allow for our frames.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import sys
import time
from typing import Any

import serial

from protocol.can_mapping import to_frames
from protocol.framing import encode_frame
from protocol.messages import Setpoint
from protocol.session import DeviceConfig, DeviceEndpoint, HostClient
from protocol.transport import CanTransport, SerialTransport
from protocol.transport.base import Transport
from protocol.transport.pty import PtyPort

SAMPLE = Setpoint(7, 1234, (0.1, 0.2, 0.3), (1.0, -1.0, 0.5), (0.01, 0.02, -0.03))


def codec_rate(seconds: float) -> float:
    """Setpoint encode + decode round trips per second."""
    encode, decode = SAMPLE.encode, Setpoint.decode
    n, began = 0, time.perf_counter()
    while time.perf_counter() - began < seconds:
        for _ in range(1000):
            decode(encode())
        n += 1000
    return n / (time.perf_counter() - began)


def stream_rate(host_link: Transport, device_link: Transport, seconds: float) -> tuple[float, int]:
    """Setpoints per second streamed, acknowledged and applied; returns (rate, retransmissions)."""
    device = DeviceEndpoint(
        device_link, DeviceConfig(fifo_depth=64, watchdog_ticks=60000, host_timeout_ticks=60000)
    )
    ticks = itertools.count()

    def idle() -> None:
        t = next(ticks)
        device.service(t)
        device.take_due(t)

    host = HostClient(host_link, idle=idle, retransmit_timeout=0.2)
    host.connect()
    host.enable()
    zeros = (0.0, 0.0, 0.0)
    applied, began = 0, time.perf_counter()
    while time.perf_counter() - began < seconds:
        for _ in range(256):
            host.submit(0, (0.1, 0.2, 0.3), zeros, zeros)
        while host.acked < host.submitted or device.applied < host.submitted:
            host.pump()
            idle()
        applied = device.applied
    rate = applied / (time.perf_counter() - began)
    host.stop()
    return rate, host.retransmissions


def can_limit() -> float:
    """Setpoints/s a 1 Mbit/s classic CAN bus carries for a 3-joint setpoint (4 frames of 8 bytes,
    11-bit ids; 111–135 µs per frame with stuffing, docs/REFERENCES.md): the worst case."""
    frames = len(to_frames(SAMPLE, 1, 0))
    return 1.0 / (frames * 135e-6)


def uart_limit(baud: int = 1_000_000) -> float:
    """Setpoints/s a UART at ``baud`` (8N1: 10 bits a byte) carries for our serial frame."""
    frame = len(encode_frame(SAMPLE.ID, 1, SAMPLE.encode(), 0))
    return baud / 10 / frame


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=2.0, help="time per measurement (default 2)")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()

    channel = f"bench-{os.getpid()}"
    can_host, can_device = CanTransport.open(channel=channel), CanTransport.open(channel=channel)
    can_rate, can_retx = stream_rate(can_host, can_device, args.seconds)
    can_host.close()
    can_device.close()

    pty = PtyPort()
    pty_device = SerialTransport(pty)
    pty_host = SerialTransport(serial.serial_for_url(pty.slave_path, timeout=0))
    pty_rate, pty_retx = stream_rate(pty_host, pty_device, args.seconds)
    pty_host.close()
    pty_device.close()

    codec = codec_rate(args.seconds)
    can_what = f"1 Mbit/s CAN, {len(to_frames(SAMPLE, 1, 0))} frames/setpoint"
    uart_what = f"1 Mbaud UART, {len(encode_frame(SAMPLE.ID, 1, SAMPLE.encode(), 0))}-byte frame"
    rows: list[dict[str, Any]] = [
        {"what": "setpoint encode+decode", "ours": codec, "unit": "msg/s", "target": 200_000,
         "limit": None, "limit_what": "-"},
        {"what": "streaming, virtual CAN bus", "ours": can_rate, "unit": "setpoints/s", "target": 5_000,
         "limit": can_limit(), "limit_what": can_what, "retransmissions": can_retx},
        {"what": "streaming, pty + serial framing", "ours": pty_rate, "unit": "setpoints/s", "target": 5_000,
         "limit": uart_limit(), "limit_what": uart_what, "retransmissions": pty_retx},
    ]  # fmt: skip
    if args.json:
        print(json.dumps(rows))
        return 0
    print(f"{'benchmark':<34}{'ours':>12}  {'target':>8}  {'link limit':>10}  ours/limit  link")
    for r in rows:
        limit = f"{r['limit']:>10.0f}" if r["limit"] else f"{'-':>10}"
        ratio = f"{r['ours'] / r['limit']:>10.2f}" if r["limit"] else f"{'-':>10}"
        print(f"{r['what']:<34}{r['ours']:>12.0f}  {r['target']:>8}  {limit}  {ratio}  {r['limit_what']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
