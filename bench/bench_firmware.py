"""Firmware benchmark: lockstep real-time factor of the whole loop, and the ISR's cycle budget.

    python bench/bench_firmware.py [--seconds S] [--json]

"direct": ISR at 1 kHz, 4 kHz plant and motors, power analyzer, holding and moving the arm with
setpoints queued directly. "over CAN": the same plus the device endpoint, a host client streaming
the paper's equal-time path at 100 Hz over the python-can virtual bus, acknowledgements, telemetry
at 100 Hz and analyzer readings at 20 Hz. The anchor is real time: a factor of 20 means one second
of simulated control in 50 ms.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from typing import Any

import numpy as np

from firmware_sim.budget import while_streaming
from firmware_sim.rig import Rig, RigConfig
from host.grid import Grid
from host.planning import plan
from host.powermap import power_map
from protocol.robot import load_robot
from protocol.session import HostClient
from protocol.transport import CanTransport


def direct(seconds: float) -> float:
    robot = load_robot()
    rig = Rig(robot, None, RigConfig(initial_deg=(0.0, 0.0, 0.0)))
    rig.enable()
    ticks = round(seconds * 1000)
    for k in range(1, ticks + 1):
        s = 0.5 - 0.5 * math.cos(2 * math.pi * k / ticks)
        rig.command(10 + k, (0.0, math.radians(90) * s, math.radians(45) * s))
    began = time.perf_counter()
    rig.run(ticks)
    return ticks / 1000 / (time.perf_counter() - began)


def over_can(seconds: float) -> float:
    robot = load_robot()
    channel = f"bench-fw-{os.getpid()}"
    device, host_link = CanTransport.open(channel=channel), CanTransport.open(channel=channel)
    rig = Rig(robot, device)
    host = HostClient(host_link, idle=rig.step)
    host.connect()
    host.enable()
    grid = Grid.for_robot(robot, "1")
    costs = power_map(robot, grid)
    path = plan(
        costs,
        grid,
        grid.index_of(("0", "0"), "s"),
        grid.index_of(("90", "0"), "g"),
        "equal-time",
        velocity_limit_rad_s=robot.limits.velocity_rad_s,
    ).path_deg
    q = np.radians(path)
    move_ticks = round(math.radians(1) / robot.limits.velocity_rad_s * 1000)
    began_tick = rig.tick
    began = time.perf_counter()
    ticks = round(seconds * 1000)
    sent = 0
    while rig.tick - began_tick < ticks:
        # keep ~0.2 s of setpoints queued: back and forth along the path at 100 Hz
        while sent * 10 < rig.tick - began_tick + 200:
            k = (sent * 10 // move_ticks) % (2 * len(q) - 2)
            p = q[k] if k < len(q) else q[2 * len(q) - 2 - k]
            host.submit(began_tick + 50 + sent * 10, (0.0, float(p[0]), float(p[1])), (0.0,) * 3, (0.0,) * 3)
            sent += 1
        host.pump()
        rig.step()
    elapsed = time.perf_counter() - began
    host.stop()
    host_link.close()
    device.close()
    return (rig.tick - began_tick) / 1000 / elapsed


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=5.0, help="simulated seconds per run (default 5)")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    robot = load_robot()
    budget = while_streaming(robot)  # the busiest path: interpolating between setpoints
    rows: dict[str, Any] = {
        "direct_rtf": direct(args.seconds),
        "over_can_rtf": over_can(args.seconds),
        "isr_cycles": budget.cycles,
        "isr_us": budget.microseconds,
        "isr_fraction_of_tick": budget.fraction,
        "mcu": budget.mcu,
    }
    if args.json:
        print(json.dumps(rows))
        return 0
    print(f"{'benchmark':<48}{'ours':>10}  {'anchor':>8}  ratio")
    print(
        f"{'lockstep, direct (ISR + plant + analyzer)':<48}{rows['direct_rtf']:>9.1f}x  {'1x':>8}  "
        f"{rows['direct_rtf']:.1f} (target ≥ 20)"
    )
    print(
        f"{'lockstep, streaming over virtual CAN':<48}{rows['over_can_rtf']:>9.1f}x  {'1x':>8}  "
        f"{rows['over_can_rtf']:.1f} (host, link and protocol included; no target)"
    )
    print(
        f"ISR cycle budget on {rows['mcu']}: {rows['isr_cycles']} cycles = {rows['isr_us']:.1f} µs "
        f"= {rows['isr_fraction_of_tick']:.1%} of a 1 kHz tick"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
