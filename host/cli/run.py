"""``armhost run``: plan, generate the trajectory, stream it to a virtual controller, report energy.

This module is the one place where the host starts a simulated device for the user: by default an
in-process controller (firmware_sim's rig) on a python-can ``virtual`` bus, in lockstep — the
simulation advances while the host waits, so a run is deterministic and faster than real time.
``--transport serial`` runs the same over the serial framing on a pty pair.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np

from host.cli.common import point_deg, step_deg, writable_path
from host.cli.plan import _grid, _index
from host.errors import CliError, HostError, RecordingError
from host.grid import Grid
from host.planning import METHODS, PlanResult, plan
from host.powermap import power_map
from host.streaming import HOLD_S, PathSamples, PathSummary, move_to, stream, summarize
from host.trajectory import MAX_RAMP_S, Trajectory, check_limits, from_path
from protocol.can_mapping import MAX_NODE_ID
from protocol.errors import ProtocolError
from protocol.messages import FAULT_TEXT, FaultCode
from protocol.robot import Robot, load_robot
from protocol.session import DeviceConfig, HostClient
from protocol.transport.base import Transport

__all__ = ["RunResult", "add_parser", "run", "run_paths"]

_channels = itertools.count()
DEFAULT_NODE = DeviceConfig().node_id  # what a controller answers as unless told otherwise


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    parser = sub.add_parser(
        "run",
        help="stream a planned path to the virtual controller and measure its energy",
        description=(
            "Plan START → GOAL, turn the path into a trajectory under the velocity limit and "
            "--acceleration-limit (corners smoothed), stream it over the protocol to a virtual controller "
            "(fixed-point CTC firmware, motors, arm, power analyzer) and report, per path, the supply "
            "energy the analyzer measured, the copper loss from telemetered currents, the duration and the "
            "maximum tracking error; with --compare, the saving against the other paths."
        ),
    )
    parser.add_argument("--start", type=point_deg, required=True, metavar="θ1,θ2", help="start pose, degrees")
    parser.add_argument("--goal", type=point_deg, required=True, metavar="θ1,θ2", help="goal pose, degrees")
    parser.add_argument("--method", choices=list(METHODS), default="exact", help="planner (default: exact)")
    parser.add_argument(
        "--compare",
        choices=list(METHODS),
        action="append",
        default=[],
        metavar="METHOD",
        help="also run METHOD's path and compare (repeatable), e.g. --compare linear",
    )
    parser.add_argument("--step", type=step_deg, default=None, metavar="DEG", help="grid step (default: 1)")
    parser.add_argument("--robot", metavar="FILE", default=None, help="robot description TOML")
    parser.add_argument(
        "--acceleration-limit",
        type=float,
        default=20.0,
        metavar="RAD_S2",
        help="joint acceleration limit of the trajectory, rad/s² (default: 20); at least the velocity limit "
        f"over {MAX_RAMP_S:g} s, the longest ramp up to speed allowed",
    )
    parser.add_argument(
        "--stream-rate",
        type=int,
        default=100,
        metavar="HZ",
        help="setpoints per second; the firmware interpolates (default: 100)",
    )
    parser.add_argument(
        "--transport",
        choices=("can", "serial"),
        default="can",
        help="link to the in-process controller: python-can virtual bus or serial on a pty (default: can)",
    )
    external = parser.add_mutually_exclusive_group()
    external.add_argument(
        "--serial",
        metavar="PORT",
        default=None,
        help="stream to an external controller on this serial port instead of an in-process one, "
        "e.g. the pty that 'armsim-device serve --serial pty' printed",
    )
    external.add_argument(
        "--can",
        metavar="INTERFACE:CHANNEL",
        default=None,
        help="stream to an external controller on this python-can bus, e.g. slcan:/dev/pts/3 "
        "or socketcan:vcan0",
    )
    parser.add_argument(
        "--node",
        type=int,
        default=None,
        metavar="N",
        help=f"node id of the external controller on --serial or --can, 0..{MAX_NODE_ID}: the --node "
        f"it was served with (default: {DEFAULT_NODE})",
    )
    parser.add_argument(
        "--bitrate", type=int, default=1_000_000, help="CAN bit rate for --can (default: 1000000)"
    )
    parser.add_argument(
        "--log",
        metavar="FILE",
        default=None,
        help="log the host's CAN traffic with can.Logger (.asc, .blf, .log, .csv…); needs --can",
    )
    parser.add_argument(
        "--record",
        metavar="FILE.rrd",
        default=None,
        help="write a Rerun recording, after the results are printed (the path is checked before streaming)",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    parser.set_defaults(func=run)


@dataclass
class RunResult:
    robot: Robot
    grid: Grid
    costs: np.ndarray
    plans: list[PlanResult]
    trajectories: list[Trajectory]
    samples: list[PathSamples]
    summaries: list[PathSummary]
    wall_s: float
    simulated_s: float
    settings: dict[str, object]


@contextmanager
def virtual_controller(
    robot: Robot, start_deg: tuple[float, float], transport: str
) -> Iterator[tuple[Transport, Callable[[], None], Callable[[], float]]]:
    """An in-process controller at rest at ``start_deg``: yields (host link, one-tick step, sim clock)."""
    from firmware_sim.rig import Rig, RigConfig  # the simulator: imported only where it is started
    from protocol.transport import CanTransport, SerialTransport
    from protocol.transport.pty import PtyPort

    config = RigConfig(initial_deg=(0.0, start_deg[0], start_deg[1]), telemetry_ticks=5)
    if transport == "can":
        channel = f"armhost-{os.getpid()}-{next(_channels)}"
        device_link: Transport = CanTransport.open(channel=channel)
        host_link: Transport = CanTransport.open(channel=channel)
    else:
        pty = PtyPort()
        device_link = SerialTransport(pty)
        host_link = SerialTransport.open(url=pty.slave_path)
    try:
        rig = Rig(robot, device_link, config)
        rig.log_digest = False
        yield host_link, rig.step, lambda: rig.tick / config.rate_hz
    finally:
        host_link.close()
        device_link.close()


def open_external(
    serial_port: str | None,
    can_spec: str | None,
    bitrate: int,
    log: str | None = None,
    node_id: int = DEFAULT_NODE,
) -> Transport:
    """The host's link to the controller with ``node_id`` running elsewhere (a process, a board)."""
    from protocol.transport import CanTransport, SerialTransport

    if not 0 <= node_id <= MAX_NODE_ID:
        raise CliError(f"--node: must be 0..{MAX_NODE_ID}, got {node_id}")
    if serial_port is not None:
        return SerialTransport.open(url=serial_port, node_id=node_id)
    assert can_spec is not None
    interface, _, channel = can_spec.partition(":")
    if not interface or not channel:
        raise CliError(f"--can: expected INTERFACE:CHANNEL such as slcan:/dev/pts/3, got {can_spec!r}")
    import can

    listener = None
    if log:
        target = writable_path(log, "--log")
        try:
            listener = can.Logger(target)
        except ValueError as exc:  # python-can: a file type it cannot write
            raise CliError(f"--log: {exc}") from None
    try:
        return CanTransport.open(
            interface=interface, channel=channel, bitrate=bitrate, node_id=node_id, listener=listener
        )
    except BaseException:
        if listener is not None:
            listener.stop()
        raise


def run_paths(
    robot: Robot,
    grid: Grid,
    start: tuple[int, int],
    goal: tuple[int, int],
    methods: list[str],
    *,
    acceleration_limit: float,
    stream_rate: int,
    transport: str = "can",
    external: Transport | None = None,
    progress: Callable[[str, float], None] | None = None,
    done: list[PathSamples] | None = None,
) -> RunResult:
    """Plan, generate and stream each method's path; the summaries and everything recorded.

    With ``external`` (a link to a running controller) every path is streamed to it, in real time,
    after an unmeasured move to the path's start; otherwise each path gets a fresh in-process
    controller at rest at its start, in lockstep. ``done`` collects the samples of finished paths
    as they finish, so that a failure later still leaves them to be recorded.
    """
    began = time.perf_counter()
    costs = power_map(robot, grid)
    vmax = robot.limits.velocity_rad_s
    plans, trajectories = [], []
    samples: list[PathSamples] = done if done is not None else []
    simulated = 0.0
    client = None
    if external is not None:
        client = HostClient(external)
        info = client.connect()
        if info.faults:
            names = [FAULT_TEXT[c] for c in FaultCode if c and info.faults & (1 << c)]
            client.clear_fault()
            print(f"note: the controller had latched: {'; '.join(names)} (cleared)", file=sys.stderr)
        client.enable()
    try:
        for method in methods:
            result = plan(costs, grid, start, goal, method, velocity_limit_rad_s=vmax)
            traj = from_path(
                np.radians(result.path_deg), velocity_limit=vmax, acceleration_limit=acceleration_limit
            )
            every = max(1, round(traj.rate_hz / stream_rate))
            report = (lambda f, m=method: progress(m, f)) if progress else None
            resistance = robot.actuator.resistance_ohm
            if client is not None:
                t0 = time.perf_counter()
                target = (float(traj.q[0, 0]), float(traj.q[0, 1]))
                move_to(client, target, velocity_limit=vmax, acceleration_limit=acceleration_limit)
                samples.append(
                    stream(
                        client,
                        traj,
                        method=method,
                        resistance_ohm=resistance,
                        every=every,
                        lead_s=0.25,  # the telemetered tick is stale by the link's latency
                        progress=report,
                    )
                )
                simulated += time.perf_counter() - t0
            else:
                start_deg = (float(result.path_deg[0, 0]), float(result.path_deg[0, 1]))
                with virtual_controller(robot, start_deg, transport) as (link, step, clock):
                    lockstep = HostClient(
                        link, clock=clock, idle=step, reply_timeout=0.05, retries=20, device_timeout=2.0
                    )
                    lockstep.connect()
                    lockstep.enable()
                    samples.append(
                        stream(
                            lockstep,
                            traj,
                            method=method,
                            resistance_ohm=resistance,
                            every=every,
                            progress=report,
                        )
                    )
                    simulated += clock()
            plans.append(result)
            trajectories.append(traj)
    finally:
        if client is not None:
            hand_back(client)
    summaries = [summarize(s) for s in samples]
    settings: dict[str, object] = {
        "velocity_limit_rad_s": vmax,
        "acceleration_limit_rad_s2": acceleration_limit,
        "stream_rate_hz": stream_rate,
        "transport": transport,
    }
    wall = time.perf_counter() - began
    return RunResult(robot, grid, costs, plans, trajectories, samples, summaries, wall, simulated, settings)


def hand_back(client: HostClient) -> None:
    """Leave an external controller disabled (its brakes hold the arm), whether the run finished,
    failed or was interrupted: a host that goes quiet after this is not a lost host, and the next
    one finds no fault latched. Best effort: a link already gone gets a note, not a second error."""
    try:
        client.disable()
    except (ProtocolError, OSError) as exc:
        print(f"note: could not disable the controller: {exc}", file=sys.stderr)


def run(args: argparse.Namespace) -> int:
    robot = load_robot(args.robot)
    grid = _grid(robot, args.step, args.robot)
    start = _index(robot, grid, args.start, "--start")
    goal = _index(robot, grid, args.goal, "--goal")
    check_limits(robot.limits.velocity_rad_s, args.acceleration_limit, what="--acceleration-limit")
    if not 1 <= args.stream_rate <= 1000:
        raise CliError("--stream-rate: must be 1..1000 Hz")
    if args.log and not args.can:
        raise CliError("--log: bus logging needs a CAN link (--can INTERFACE:CHANNEL)")
    if args.node is not None and not (args.serial or args.can):
        raise CliError("--node: selects an external controller; needs --serial or --can")
    if args.record:  # before anything is streamed: a bad path must not cost the run
        writable_path(args.record, "--record", RecordingError)
    methods = [args.method] + [m for m in args.compare if m != args.method]
    tty = sys.stderr.isatty() and not args.json

    def progress(method: str, fraction: float) -> None:
        bar = "#" * round(fraction * 30)
        print(f"\rstreaming {method:<10} [{bar:<30}] {fraction:4.0%}", end="", file=sys.stderr, flush=True)

    external = (
        open_external(
            args.serial, args.can, args.bitrate, args.log, DEFAULT_NODE if args.node is None else args.node
        )
        if args.serial or args.can
        else None
    )
    # what the run went over, as it is recorded: the in-process link, or the external port
    link = f"serial {args.serial}" if args.serial else f"can {args.can}" if args.can else args.transport
    done: list[PathSamples] = []
    try:
        result = run_paths(
            robot,
            grid,
            start,
            goal,
            methods,
            acceleration_limit=args.acceleration_limit,
            stream_rate=args.stream_rate,
            transport=link,
            external=external,
            progress=progress if tty else None,
            done=done,
        )
    except Exception:
        if tty:
            print(file=sys.stderr)
        if args.record and done:  # keep what was measured before the failure
            try:
                write_recording(
                    args.record,
                    partial_result(
                        robot, grid, start, goal, done, args.acceleration_limit, args.stream_rate, link
                    ),
                )
            except (HostError, OSError) as exc:  # report it, and still raise the failure that stopped us
                print(f"note: could not record the {len(done)} finished path(s): {exc}", file=sys.stderr)
            else:
                print(f"note: recorded the {len(done)} finished path(s) to {args.record}", file=sys.stderr)
        raise
    finally:
        if external is not None:
            external.close()
    if tty:
        print("\r" + " " * 60 + "\r", end="", file=sys.stderr)
    # the results first: if the recording cannot be written after all, nothing measured is lost
    if args.json:
        print(json.dumps(to_json(result, args)), flush=True)
    else:
        print(render(result, args), flush=True)
    if args.record:
        write_recording(args.record, result)
        if not args.json:
            print(f"recording: {args.record}")
    return 0


def write_recording(path: str, result: RunResult) -> None:
    """:func:`host.recording.record`, its :class:`RecordingError` naming ``--record``."""
    from host.recording import record  # rerun-sdk: imported only when recording

    try:
        record(path, result)
    except RecordingError as exc:
        raise RecordingError(f"--record: {exc}") from exc


def partial_result(
    robot: Robot,
    grid: Grid,
    start: tuple[int, int],
    goal: tuple[int, int],
    done: list[PathSamples],
    acceleration_limit: float,
    stream_rate: int,
    transport: str,
) -> RunResult:
    """A :class:`RunResult` of the paths that finished before a failure (planning is deterministic,
    so their plans are recomputed)."""
    costs = power_map(robot, grid)
    vmax = robot.limits.velocity_rad_s
    plans = [plan(costs, grid, start, goal, s.method, velocity_limit_rad_s=vmax) for s in done]
    trajectories = [
        from_path(np.radians(p.path_deg), velocity_limit=vmax, acceleration_limit=acceleration_limit)
        for p in plans
    ]
    settings: dict[str, object] = {
        "velocity_limit_rad_s": vmax,
        "acceleration_limit_rad_s2": acceleration_limit,
        "stream_rate_hz": stream_rate,
        "transport": transport,
        "partial": True,
    }
    return RunResult(
        robot, grid, costs, plans, trajectories, list(done), [summarize(s) for s in done], 0.0, 0.0, settings
    )


def saving_pct(summaries: list[PathSummary], baseline: str = "linear", copper: bool = False) -> float | None:
    """Saving of the first path against ``baseline`` (percent) in supply energy, or in copper loss."""
    by = {s.method: s for s in summaries}
    main = summaries[0].method
    if baseline not in by or main == baseline:
        return None
    if copper:
        return 100.0 * (1.0 - by[main].copper_loss_j / by[baseline].copper_loss_j)
    return 100.0 * (1.0 - by[main].energy_j / by[baseline].energy_j)


def paths_json(
    summaries: list[PathSummary], moves: list[int], grid_costs: list[float]
) -> list[dict[str, object]]:
    return [
        {**s.to_json(), "moves": m, "grid_cost": c}
        for s, m, c in zip(summaries, moves, grid_costs, strict=True)
    ]


def paths_table(summaries: list[PathSummary], moves: list[int]) -> list[str]:
    lines = [
        f"{'path':<11}{'moves':>6}{'duration':>10}{'supply energy':>15}{'copper loss':>13}{'max error':>11}"
    ]
    for s, m in zip(summaries, moves, strict=True):
        lines.append(
            f"{s.method:<11}{m:>6}{s.duration_s:>9.3f}s{s.energy_j:>13.4f} J{s.copper_loss_j:>11.4f} J"
            f"{np.degrees(s.max_tracking_error_rad):>10.3f}°"
        )
    saving = saving_pct(summaries)
    if saving is not None:
        lines.append(
            f"saving of {summaries[0].method} against linear: {saving:.1f}% of the supply energy, "
            f"{saving_pct(summaries, copper=True):.1f}% of the copper loss"
        )
        windows = ", ".join(f"{s.window_s:.2f} s" for s in summaries)
        lines.append(
            f"(each path measured over its own window of whole analyzer updates: its duration plus at "
            f"least {HOLD_S:g} s of holding; {windows})"
        )
    return lines


def to_json(result: RunResult, args: argparse.Namespace) -> dict[str, object]:
    return {
        "start_deg": [float(v) for v in result.plans[0].path_deg[0]],
        "goal_deg": [float(v) for v in result.plans[0].path_deg[-1]],
        **result.settings,
        "paths": paths_json(
            result.summaries, [p.moves for p in result.plans], [p.cost for p in result.plans]
        ),
        "saving_pct": saving_pct(result.summaries),
        "copper_saving_pct": saving_pct(result.summaries, copper=True),
        "wall_s": result.wall_s,
        "simulated_s": result.simulated_s,
        "real_time_factor": result.simulated_s / result.wall_s if result.wall_s > 0 else None,
        "record": args.record,
    }


def render(result: RunResult, args: argparse.Namespace) -> str:
    p0 = result.plans[0].path_deg
    if args.serial or args.can:
        link = f"serial {args.serial}" if args.serial else f"CAN {args.can}"
        link += " (external controller, real time)"
    else:
        link = "CAN (virtual bus)" if args.transport == "can" else "serial (pty)"
    lines = [
        f"({p0[0, 0]:g}°, {p0[0, 1]:g}°) → ({p0[-1, 0]:g}°, {p0[-1, 1]:g}°), velocity ≤ "
        f"{result.robot.limits.velocity_rad_s:g} rad/s, acceleration ≤ {args.acceleration_limit:g} rad/s², "
        f"{args.stream_rate} setpoints/s over {link}",
        *paths_table(result.summaries, [p.moves for p in result.plans]),
        f"{result.simulated_s:.2f} s simulated in {result.wall_s:.2f} s "
        f"({result.simulated_s / result.wall_s:.0f}× real time)",
    ]
    return "\n".join(lines)
