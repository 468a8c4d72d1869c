"""``armhost reproduce``: the paper's experiments (:mod:`host.paper`), its figures beside ours."""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from pathlib import Path

from host.arguments import acceleration_limit_of, add_acceleration_limit, duration_text, writable_path
from host.errors import CliError, GridError
from host.grid import Grid
from protocol.robot import load_robot

__all__ = ["add_parser", "run"]

log = logging.getLogger("host.cli")

# The pose sweep holds every pose for 0.5 s of simulated time; the rig runs ~40× real time here, so
# about this many seconds of wall time per pose (used only for the estimate printed before a long sweep).
SECONDS_PER_POSE = 0.012
LONG_S = 60.0  # a sweep expected to take longer than this is announced with its estimate


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    from host import paper

    parser = sub.add_parser(
        "reproduce",
        help="run the paper's experiments and compare with its figures",
        description=(paper.__doc__ or "").split("\n\n")[0].replace("``", ""),
    )
    parser.add_argument("--robot", metavar="FILE", default=None, help="robot description TOML")
    add_acceleration_limit(parser, "the trajectories")
    parser.add_argument(
        "--sweep-step",
        type=float,
        default=15.0,
        metavar="DEG",
        help="grid step of the pose sweep, degrees (default: 15; each pose costs about "
        f"{SECONDS_PER_POSE * 1e3:.0f} ms: 0.5 would take about 50 minutes)",
    )
    parser.add_argument("--figures", metavar="DIR", default=None, help="save the figures as PNG into DIR")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from host import paper
    from host.trajectory import check_limits

    robot = load_robot(args.robot)
    args.acceleration_limit = acceleration_limit_of(args, robot)  # the robot file's by default
    check_limits(robot.limits.velocity_rad_s, args.acceleration_limit, what="--acceleration-limit")
    try:
        grid = Grid.for_robot(robot, str(args.sweep_step))
    except GridError as exc:
        raise GridError(f"--sweep-step: {str(exc).removeprefix('step: ')}") from None
    poses = grid.shape[0] * grid.shape[1]
    estimate = poses * SECONDS_PER_POSE
    if estimate > LONG_S:
        log.warning(
            "the pose sweep at %g° holds %s poses: about %s (Ctrl-C stops it)",
            args.sweep_step,
            f"{poses:,}",
            duration_text(estimate),
        )
    if args.figures:  # before the experiments: a bad directory must not cost them
        from host.figures import pyplot

        writable_path(args.figures, "--figures", directory=True)
        pyplot()
    tty = sys.stderr.isatty() and not args.json
    began = time.perf_counter()

    def progress(fraction: float) -> None:
        elapsed = time.perf_counter() - began
        eta = elapsed / fraction * (1 - fraction) if fraction > 0 else 0.0
        bar = "#" * round(fraction * 30)
        print(
            f"\rpose sweep [{bar:<30}] {fraction:4.0%} {duration_text(eta)} left ",
            end="",
            file=sys.stderr,
            flush=True,
        )

    try:
        result = paper.reproduce(robot, args.acceleration_limit, args.sweep_step, progress if tty else None)
    except ValueError as exc:
        raise CliError(str(exc)) from exc
    finally:
        if tty:
            print("\r" + " " * 70 + "\r", end="", file=sys.stderr)
    doc = result.doc
    if args.figures:
        from host.figures import FIGURES

        doc["figures"] = [str(Path(args.figures) / name) for name in FIGURES]
    # the results first: if the figures cannot be saved after all, nothing computed is lost
    print(json.dumps(doc) if args.json else paper.render(doc), flush=True)
    if args.figures:
        from host.figures import save_figures

        written = save_figures(Path(args.figures), robot, result.comparisons, result.sweep)
        if not args.json:
            print("figures: " + ", ".join(written))
    return 0
