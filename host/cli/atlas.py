"""``armhost atlas``: the savings atlas over a set of moves, on a Dask cluster; ``armhost atlas report
DIR`` reads one back. The work is :mod:`host.atlas`'s; this module parses, calls and prints."""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from pathlib import Path
from typing import Any

from host.arguments import (
    acceleration_limit_of,
    add_acceleration_limit,
    duration_text,
    point_deg,
    step_deg,
    writable_path,
)
from host.errors import CliError
from host.optimal import MOTION_METHODS

__all__ = ["add_parser"]

log = logging.getLogger("host.cli")


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    from host.atlas.engine import DEFAULT_BATCH, DEFAULT_METHODS, DEFAULT_WORKERS

    parser = sub.add_parser(
        "atlas",
        help="measure every method's saving over a set of moves (a savings atlas), on a Dask cluster",
        description=(
            "Run a set of moves (sampled over the joint limits, a grid of goals from one start, or a file), "
            "each through the comparison 'armhost run' makes (every method, one window per move, the rig's "
            "analyzer as the judge, the energy model's prediction beside it), on a Dask distributed cluster "
            "(by default a local one on 127.0.0.1), and store one row per move × method in a Parquet "
            "dataset DIR (--out) that --resume continues after any interruption. 'armhost atlas report DIR' "
            "prints and draws what it holds."
        ),
    )
    _add_move_arguments(parser)
    _add_run_arguments(parser, DEFAULT_METHODS)
    _add_cluster_arguments(parser, DEFAULT_WORKERS, DEFAULT_BATCH)
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of the report")
    parser.set_defaults(func=run)
    _add_report_parser(parser.add_subparsers(dest="atlas_command", metavar="report"))


def _add_move_arguments(parser: argparse.ArgumentParser) -> None:
    """Which moves: --moves, --goals-from or --moves-file, and where the atlas is kept."""
    moves = parser.add_mutually_exclusive_group()
    moves.add_argument(
        "--moves", type=int, default=None, metavar="N", help="sample N moves over the joint limits"
    )
    moves.add_argument(
        "--goals-from",
        type=point_deg,
        default=None,
        metavar="θ1,θ2",
        help="every goal of a grid (--goal-step) from this start, degrees",
    )
    moves.add_argument(
        "--moves-file",
        metavar="FILE",
        default=None,
        help="the moves of FILE: CSV with columns start_theta1,start_theta2,goal_theta1,goal_theta2 "
        '(degrees), or JSON [{"start": [θ1, θ2], "goal": [θ1, θ2]}, …]',
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of --moves (default: 0)")
    parser.add_argument(
        "--goal-step",
        type=step_deg,
        default="15",
        metavar="DEG",
        help="goal grid step of --goals-from (default: 15)",
    )
    parser.add_argument("--out", metavar="DIR", default=None, help="the atlas directory (a Parquet dataset)")
    parser.add_argument(
        "--resume", action="store_true", help="continue the atlas in --out: run only the moves not stored"
    )


def _add_run_arguments(parser: argparse.ArgumentParser, default_methods: tuple[str, ...]) -> None:
    """How each move is run: the options of ``armhost run`` that an atlas keeps for every move."""
    parser.add_argument(
        "--method",
        choices=list(MOTION_METHODS),
        action="append",
        default=None,
        metavar="METHOD",
        help=f"a method to run on every move (repeatable; default: {', '.join(default_methods)}); "
        "linear, the baseline of the savings, is always run",
    )
    parser.add_argument(
        "--step", type=step_deg, default=None, metavar="DEG", help="planning grid step (default: 1)"
    )
    parser.add_argument("--robot", metavar="FILE", default=None, help="robot description TOML")
    add_acceleration_limit(parser, "the trajectories")
    parser.add_argument(
        "--deadline",
        type=_deadline,
        default="slowest",
        metavar="slowest|linear|SECONDS",
        help="each move's deadline: slowest = the longest of the grid methods' paths at the velocity limit, "
        "so that every method arrives and all are compared over one window (default); linear = the "
        "straight path's, as 'armhost run' (slower paths are then late and not compared); or seconds",
    )
    parser.add_argument(
        "--stream-rate", type=int, default=100, metavar="HZ", help="setpoints per second (default: 100)"
    )
    parser.add_argument(
        "--transport",
        choices=("can", "serial"),
        default="can",
        help="link to the in-process rig (default: can)",
    )


def _add_cluster_arguments(parser: argparse.ArgumentParser, workers: int, batch: int) -> None:
    """Where the moves run: a local cluster of ``workers`` processes or a scheduler, in batches."""
    parser.add_argument(
        "--workers",
        type=int,
        default=workers,
        metavar="N",
        help=f"worker processes of the local cluster (default: {workers})",
    )
    parser.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        default=None,
        help="run on the Dask cluster whose scheduler is at ADDRESS (tcp://host:port) instead of a local one",
    )
    parser.add_argument(
        "--dashboard",
        action="store_true",
        help="serve the local cluster's dashboard on 127.0.0.1:8787 (without it, no HTTP port is opened)",
    )
    parser.add_argument(
        "--batch",
        type=int,
        default=batch,
        metavar="N",
        help=f"moves per task, and per stored file (default: {batch})",
    )


def _add_report_parser(reports: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    report = reports.add_parser(
        "report",
        help="print (and draw) what an atlas holds",
        description="Per method: the distribution of the saving against linear (min, quartiles, max), the "
        "share of moves on which it loses, its worst moves and its supply energy above the optimal motion's.",
    )
    report.add_argument("dir", metavar="DIR", help="the atlas directory")
    report.add_argument("--json", action="store_true", help="print one JSON object")
    report.add_argument("--figures", metavar="DIR", default=None, help="save the figures as PNG into DIR")
    report.add_argument(
        "--worst", type=int, default=3, metavar="N", help="worst moves listed per method (default: 3)"
    )
    report.set_defaults(func=report_command)


def _deadline(text: str) -> str:
    from host.atlas.engine import deadline_setting
    from host.errors import AtlasError

    try:
        return deadline_setting(text)
    except AtlasError as exc:
        raise argparse.ArgumentTypeError(str(exc).removeprefix("--deadline: ")) from None


def _moves(args: argparse.Namespace, robot: Any, grid: Any) -> tuple[list[Any], dict[str, Any]]:
    from host.atlas.moves import goal_grid, read_moves_file, sample_moves

    if args.moves is not None:
        return sample_moves(grid, args.moves, args.seed), {
            "kind": "sampled",
            "moves": args.moves,
            "seed": args.seed,
        }
    if args.goals_from is not None:
        return goal_grid(grid, args.goals_from, args.goal_step), {
            "kind": "goals",
            "start_deg": list(args.goals_from),
            "goal_step_deg": args.goal_step,
        }
    if args.moves_file is not None:
        return read_moves_file(args.moves_file), {"kind": "file", "path": args.moves_file}
    raise CliError("atlas: which moves? --moves N, --goals-from θ1,θ2 or --moves-file FILE")


def run(args: argparse.Namespace) -> int:
    from host.atlas import require_extra

    require_extra()  # before the modules that import it
    from host.arguments import grid_for
    from host.atlas.engine import DEFAULT_METHODS, Job, Settings, batches, code_version, eta, run_atlas
    from host.atlas.moves import index_moves
    from host.atlas.report import atlas_summary, render
    from host.atlas.store import Store, read_table
    from host.experiment import BASELINE
    from host.trajectory import check_limits
    from protocol.robot import load_robot, robot_text

    _check_options(args)
    robot = load_robot(args.robot)
    args.acceleration_limit = acceleration_limit_of(args, robot)  # the robot file's by default
    check_limits(robot.limits.velocity_rad_s, args.acceleration_limit, what="--acceleration-limit")
    grid = grid_for(robot, args.step, args.robot)
    moves, source = _moves(args, robot, grid)
    what = "--moves-file" if args.moves_file else "--goals-from" if args.goals_from else "--moves"
    index_moves(robot, grid, moves, what)
    methods = list(dict.fromkeys(args.method or DEFAULT_METHODS))
    if BASELINE not in methods:
        methods.append(BASELINE)
    settings = Settings(
        tuple(methods), args.step, args.acceleration_limit, args.stream_rate, args.deadline, args.transport
    )
    job = Job.of(robot_text(args.robot), settings, code_version())
    writable_path(args.out, "--out", directory=True)
    store = Store(
        args.out,
        {
            "robot_digest": job.robot_digest,
            "settings": settings.to_json(),
            "moves": [m.to_json() for m in moves],
            "source": source,
            "robot_file": args.robot,
            "code_version": job.code_version,
        },
        resume=args.resume,
    )
    if store.manifest.get("code_version") != job.code_version:
        log.warning(
            "%s was started by code %s; the rows added now are of %s",
            args.out,
            store.manifest.get("code_version"),
            job.code_version,
        )
    stored = store.stored_moves()
    pending = [m for m in moves if m.id not in stored]
    show = sys.stderr.isatty() and not args.quiet and not args.json
    began = time.perf_counter()

    def progress(done: int, total: int) -> None:
        left = eta(done, total, time.perf_counter() - began)
        bar = "#" * round(30 * done / total) if total else ""
        when = "" if left == float("inf") else f" {duration_text(left)} left"
        print(f"\ratlas [{bar:<30}] {done}/{total} moves{when}   ", end="", file=sys.stderr, flush=True)

    def started(where: str) -> None:
        (log.warning if args.dashboard else log.info)("scheduler %s", where)

    if pending:
        if not args.verbose:
            logging.getLogger("distributed").setLevel(logging.ERROR)
        try:
            run_atlas(
                job,
                batches(pending, args.batch),
                store.append,
                scheduler=args.scheduler,
                workers=args.workers,
                dashboard=args.dashboard,
                progress=progress if show else None,
                started=started,
            )
        finally:
            if show:
                print("\r" + " " * 72 + "\r", end="", file=sys.stderr, flush=True)
    wall = time.perf_counter() - began
    doc = atlas_summary(read_table(args.out).to_pylist(), store.manifest)
    run_doc = {"out": args.out, "ran_moves": len(pending), "stored_before": len(stored), "wall_s": wall}
    if args.json:
        print(json.dumps({**run_doc, **doc}), flush=True)
    else:
        print("\n".join(render(doc)))
        print(
            f"{args.out}: {len(pending)} move(s) run in {wall:.1f} s"
            + (f", {len(stored)} were stored already" if stored else "")
            + f"; armhost atlas report {args.out} --figures DIR draws it"
        )
    return 0


def _check_options(args: argparse.Namespace) -> None:
    """The options that need no robot, checked before anything is loaded; :class:`CliError` naming
    the option."""
    from host.experiment import MAX_STREAM_RATE_HZ

    if args.out is None:
        raise CliError("atlas: --out DIR is needed (where the atlas is stored)")
    if args.batch < 1:
        raise CliError(f"--batch: must be at least 1, got {args.batch}")
    if not 1 <= args.workers <= 1024:
        raise CliError(f"--workers: must be 1..1024, got {args.workers}")
    if args.scheduler is not None and args.dashboard:
        raise CliError("--dashboard: serves a local cluster's dashboard; a --scheduler has its own")
    if not 1 <= args.stream_rate <= MAX_STREAM_RATE_HZ:
        raise CliError(f"--stream-rate: must be 1..{MAX_STREAM_RATE_HZ} Hz, got {args.stream_rate}")


def report_command(args: argparse.Namespace) -> int:
    from host.atlas import require_extra

    require_extra()  # before the modules that import it
    from host.atlas.report import atlas_summary, render
    from host.atlas.store import MANIFEST, read_table

    if args.worst < 0:
        raise CliError(f"--worst: must be 0 or more, got {args.worst}")
    table = read_table(args.dir)
    manifest = json.loads((Path(args.dir) / MANIFEST).read_text(encoding="utf-8"))
    if args.figures:
        from host.figures import pyplot

        writable_path(args.figures, "--figures", directory=True)
        pyplot()
    rows = table.to_pylist()
    doc = atlas_summary(rows, manifest, worst=args.worst)
    if args.figures:
        from host.atlas.figures import FIGURES

        doc["figures"] = [str(Path(args.figures) / name) for name in FIGURES]
    print(json.dumps(doc) if args.json else "\n".join(render(doc)), flush=True)
    if args.figures:
        from host.atlas.figures import save_figures

        written = save_figures(Path(args.figures), rows, manifest)
        if not args.json:
            print("figures: " + ", ".join(written))
    return 0
