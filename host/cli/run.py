"""``armhost run``: plan the motions, stream them to a controller, report what the analyzer measured.

By default the controller is started in-process (firmware_sim's rig) on a python-can ``virtual``
bus, in lockstep; the link options (:mod:`protocol.cli.link_options`: ``--serial URL``, or
python-can's ``-i/-c/-b…`` and configuration) stream to one running elsewhere. ``--log`` writes a
bus log of either. The work is done by the front door's :func:`host.api.plan_move` and
:class:`host.experiment.Experiment` on a :mod:`host.devices` controller; this module parses, calls
and prints.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys

from host.api import plan_move
from host.arguments import (
    acceleration_limit_of,
    add_acceleration_limit,
    grid_for,
    naming_option,
    point_deg,
    pose_index,
    step_deg,
    writable_path,
)
from host.devices import Controller, FirmwareName, LinkedController, VirtualController
from host.errors import CliError, HostError, RecordingError
from host.experiment import Comparison, Experiment
from host.optimal import MOTION_METHODS, OPTIMAL
from host.report import not_followed, off_prediction, paths_table, report_of, summary_json
from protocol.cli.link_options import LinkOptions, add_link_arguments, link_options, open_link, open_log
from protocol.robot import Robot, load_robot

__all__ = ["add_parser", "run"]

log = logging.getLogger("host.cli")

NOT_A_RESULT = 3  # exit status of a comparison with a motion not followed, or measured off its prediction


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    parser = sub.add_parser(
        "run",
        help="stream planned motions to a controller and measure their energy",
        description=(
            "Plan START → GOAL with each method, stream every motion over the protocol to a controller "
            "(by default a virtual one: fixed-point CTC firmware, motors, arm, power analyzer) and report, "
            "per motion, the supply energy the analyzer measured, the copper loss from telemetered currents, "
            "the duration and the maximum tracking error; with --compare, the saving of the first against "
            "linear. Every motion compared is measured over the same window: from its start, the deadline "
            "plus settling (a motion that arrives early holds at the goal, and that holding counts)."
        ),
    )
    parser.add_argument("--start", type=point_deg, required=True, metavar="θ1,θ2", help="start pose, degrees")
    parser.add_argument("--goal", type=point_deg, required=True, metavar="θ1,θ2", help="goal pose, degrees")
    parser.add_argument(
        "--method",
        choices=list(MOTION_METHODS),
        default=OPTIMAL,
        help="the motion judged: optimal = the one the energy model says spends least supply energy over "
        "the window (default); exact, paper, equal-time, linear = the paper's grid paths, timed at the "
        "velocity limit",
    )
    parser.add_argument(
        "--compare",
        choices=list(MOTION_METHODS),
        action="append",
        default=[],
        metavar="METHOD",
        help="also run METHOD's motion and compare (repeatable), e.g. --compare linear",
    )
    parser.add_argument("--step", type=step_deg, default=None, metavar="DEG", help="grid step (default: 1)")
    parser.add_argument("--robot", metavar="FILE", default=None, help="robot description TOML")
    add_acceleration_limit(parser)
    parser.add_argument(
        "--deadline",
        type=float,
        default=None,
        metavar="SECONDS",
        help="be at the goal by this time from the start; every motion is measured over the deadline plus "
        "settling (default: the duration of the straight path at the velocity limit, the paper's baseline)",
    )
    parser.add_argument(
        "--stream-rate",
        type=int,
        default=100,
        metavar="HZ",
        help="setpoints per second; the firmware interpolates between them (default: 100)",
    )
    parser.add_argument(
        "--transport",
        choices=("can", "serial"),
        default="can",
        help="link to the in-process controller: python-can virtual bus or the serial framing on a socket "
        "pair (default: can); "
        "--serial or a CAN bus (-i/-c…) streams to an external controller instead",
    )
    parser.add_argument(
        "--firmware",
        choices=("c", "python"),
        default=None,
        help="the in-process controller's firmware: the C one or the Python model it is held to bit "
        "for bit (default: c where it is built, else python); the JSON says which ran",
    )
    # the link to an external controller, and --log (of any link, the in-process one included)
    add_link_arguments(parser)
    parser.add_argument(
        "--record",
        metavar="FILE.rrd",
        default=None,
        help="write a Rerun recording, after the results are printed (the path is checked before streaming)",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    robot = load_robot(args.robot)
    args.acceleration_limit = acceleration_limit_of(args, robot)
    grid = grid_for(robot, args.step, args.robot)  # the poses checked first, naming their options
    pose_index(robot, grid, args.start, "--start")
    pose_index(robot, grid, args.goal, "--goal")
    link = link_options(args)  # checked before anything is planned; opened after
    if link.node_given and link.kind is None:
        raise CliError("--node: selects an external controller; needs --serial or a CAN bus (-i/-c, --can)")
    if args.firmware is not None and link.kind is not None:
        raise CliError("--firmware: selects the in-process controller's; an external controller runs its own")
    if args.record:  # before anything is streamed: a bad path must not cost the run
        writable_path(args.record, "--record", RecordingError)
    if args.log:
        writable_path(args.log, "--log")
    try:
        planned = plan_move(
            args.start,
            args.goal,
            [args.method, *args.compare],
            robot=robot,
            step_deg=args.step,
            acceleration_limit=args.acceleration_limit,
            stream_rate=args.stream_rate,
            deadline_s=args.deadline,
        )
    except HostError as exc:
        raise CliError(str(naming_option(exc))) from exc
    experiment = Experiment(planned)
    tty = sys.stderr.isatty() and not args.json

    def progress(method: str, fraction: float) -> None:
        bar = "#" * round(fraction * 30)
        print(f"\rstreaming {method:<10} [{bar:<30}] {fraction:4.0%}", end="", file=sys.stderr, flush=True)

    controller = _controller(link, args.transport, robot, args.firmware)
    try:
        comparison = experiment.run(controller, progress if tty else None)
    except HostError as exc:  # failed, or refused before streaming: name the option that decides it
        if tty:
            print(file=sys.stderr)
        # one error line: what the clean-up has to say (a controller that died cannot be disabled;
        # what was recorded) is part of the failure, not warnings of its own
        told = _close_telling(controller)
        if args.record and experiment.finished:
            told.append(_record_partial(args.record, experiment.result()))
        raise type(exc)("; ".join([str(naming_option(exc)), *told])) from exc
    except BaseException:  # interrupted: keep what was measured before
        if tty:
            print(file=sys.stderr)
        if args.record and experiment.finished:
            log.warning("%s", _record_partial(args.record, experiment.result()))
        raise
    finally:
        controller.close()
    if tty:
        print("\r" + " " * 60 + "\r", end="", file=sys.stderr)
    # the results first: if the recording cannot be written after all, nothing measured is lost
    if args.json:
        print(json.dumps({**to_json(comparison, args), "firmware": controller.firmware}), flush=True)
    else:
        print(render(comparison, args), flush=True)
    if args.record:
        write_recording(args.record, comparison)
        if not args.json:
            print(f"recording: {args.record}")
    lost = not_followed(report_of(comparison))
    for s in comparison.summaries:
        if s.saturated_s > 0 and s.tracking_ok is not False:
            log.warning(
                "%s: the actuators reached their current or duty limit for %.2f s (still within the "
                "tracking bound)",
                s.method,
                s.saturated_s,
            )
        if s.over_range_s > 0:
            log.warning(
                "%s: the power analyzer was over range for %.2f s of its window (its input clipped "
                "until it ranged up, as the WT3000's -OL-): the measured energy is under-read",
                s.method,
                s.over_range_s,
            )
    lost += off_prediction(report_of(comparison))
    for sentence in lost:
        log.error("%s: no saving is reported", sentence)
    return NOT_A_RESULT if lost else 0


def _controller(link: LinkOptions, transport: str, robot: Robot, firmware: FirmwareName | None) -> Controller:
    if link.kind is None:  # in-process; its bus log, if any, spans every motion's bus
        return VirtualController(
            robot, transport, bus_log=open_log(link.log) if link.log else None, firmware=firmware
        )
    opened, where = open_link(link)
    return LinkedController(opened, where)


def write_recording(path: str, comparison: Comparison) -> None:
    """:func:`host.recording.record`, its :class:`RecordingError` naming ``--record``."""
    from host.recording import record  # rerun-sdk: imported only when recording

    try:
        record(path, comparison)
    except RecordingError as exc:
        raise RecordingError(f"--record: {exc}") from exc


class _Held(logging.Filter):
    """Holds back the warnings of a logger, to be told otherwise."""

    def __init__(self) -> None:
        super().__init__()
        self.messages: list[str] = []

    def filter(self, record: logging.LogRecord) -> bool:
        if record.levelno >= logging.ERROR:
            return True
        self.messages.append(record.getMessage())
        return False


def _close_telling(controller: Controller) -> list[str]:
    """Close ``controller`` after a failure; returns what handing it back had to warn of (a
    controller that died cannot be disabled), instead of logging it."""
    devices = logging.getLogger("host.devices")
    held = _Held()
    devices.addFilter(held)
    try:
        controller.close()
    finally:
        devices.removeFilter(held)
    return held.messages


def _record_partial(path: str, comparison: Comparison) -> str:
    """Record the paths that finished before a failure; says what became of them (a recording that
    cannot be written does not hide the failure that stopped the run)."""
    count = len(comparison.samples)
    paths = f"{count} finished path{'' if count == 1 else 's'}"
    try:
        write_recording(path, comparison)
    except (HostError, OSError) as exc:
        return f"could not record the {paths}: {exc}"
    return f"recorded the {paths} to {path}"


def to_json(comparison: Comparison, args: argparse.Namespace) -> dict[str, object]:
    return {
        "start_deg": list(comparison.start_deg),
        "goal_deg": list(comparison.goal_deg),
        **comparison.settings,
        **summary_json(report_of(comparison)),
        "wall_s": comparison.wall_s,
        "device_s": comparison.device_s,
        "real_time_factor": comparison.device_s / comparison.wall_s if comparison.wall_s > 0 else None,
        "record": args.record,
    }


def render(comparison: Comparison, args: argparse.Namespace) -> str:
    (s1, s2), (g1, g2) = comparison.start_deg, comparison.goal_deg
    if link_options(args).kind is not None:
        link = f"{str(comparison.settings['transport']).replace('can ', 'CAN ', 1)} (external controller)"
    else:
        link = "CAN (virtual bus)" if args.transport == "can" else "serial (pty)"
    lines = [
        f"({s1:g}°, {s2:g}°) → ({g1:g}°, {g2:g}°), velocity ≤ "
        f"{comparison.robot.limits.velocity_rad_s:g} rad/s, acceleration ≤ "
        f"{comparison.settings['acceleration_limit_rad_s2']:g} rad/s², {args.stream_rate} setpoints/s over "
        f"{link}",
        *paths_table(report_of(comparison)),
        f"{comparison.device_s:.2f} s of controller time in {comparison.wall_s:.2f} s "
        f"({_times(comparison.device_s / comparison.wall_s)} real time)",
    ]
    return "\n".join(lines)


def _times(factor: float) -> str:
    """A real-time factor: whole below 1× only to two significant digits (0.34×), not as 0×."""
    return f"{factor:.2g}×" if factor < 0.995 else f"{factor:.0f}×"
