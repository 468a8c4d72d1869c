"""``armhost plan``: plan one move on the power map and print it."""

from __future__ import annotations

import argparse
import json
import time

from host.arguments import (
    degrees_text,
    grid_for,
    point_deg,
    pose_index,
    step_deg,
    writable_path,
    write_json_file,
)
from host.errors import CliError
from host.grid import MAX_NODES
from host.planning import METHODS, PlanResult, plan
from host.powermap import power_map
from protocol.robot import Robot, load_robot

__all__ = ["add_parser", "run"]


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    parser = sub.add_parser(
        "plan",
        help="plan a minimum-holding-energy joint path",
        description=(
            "Plan a joint path from START to GOAL on the gravity power map W = τ1² + τ2² over the "
            "(θ1, θ2) grid, 8-connected, a diagonal move taking as long as an axial one. "
            "Methods: exact = minimum ΣW over every node (start and goal included); "
            "paper = the paper's flow chart (stops when the goal enters the open list); "
            "equal-time = minimum ΣW with as many moves as the straight path; "
            "linear = the straight joint path."
        ),
    )
    parser.add_argument(
        "--start", type=point_deg, required=True, metavar="θ1,θ2", help="start pose in degrees, e.g. 0,0"
    )
    parser.add_argument(
        "--goal", type=point_deg, required=True, metavar="θ1,θ2", help="goal pose in degrees, e.g. 90,0"
    )
    parser.add_argument(
        "--step",
        type=step_deg,
        default=None,
        metavar="DEG",
        help="grid step in degrees; must divide both ranges and make at most "
        f"{MAX_NODES:,} nodes (default: the robot file's, 1)",
    )
    parser.add_argument("--method", choices=list(METHODS), default="exact", help="planner (default: exact)")
    parser.add_argument(
        "--robot",
        metavar="FILE",
        default=None,
        help="robot description TOML (default: the packaged paper arm)",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of a summary")
    parser.add_argument(
        "--output", metavar="FILE", default=None, help="also write the full result as JSON to FILE"
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    began = time.perf_counter()
    if args.output:
        writable_path(args.output, "--output")
    robot = load_robot(args.robot)
    grid = grid_for(robot, args.step, args.robot)
    start = pose_index(robot, grid, args.start, "--start")
    goal = pose_index(robot, grid, args.goal, "--goal")
    costs = power_map(robot, grid)
    result = plan(costs, grid, start, goal, args.method, velocity_limit_rad_s=robot.limits.velocity_rad_s)
    payload = result.to_json()
    payload["robot"] = robot.name
    payload["velocity_limit_rad_s"] = robot.limits.velocity_rad_s
    if args.json:
        print(json.dumps(payload))
    else:
        baseline = None
        if args.method != "linear":
            baseline = plan(
                costs, grid, start, goal, "linear", velocity_limit_rad_s=robot.limits.velocity_rad_s
            )
        print(_summary(result, baseline, robot, time.perf_counter() - began))
    if args.output:  # after the result is printed: a failure here loses nothing
        try:
            write_json_file(args.output, payload)
        except OSError as exc:
            raise CliError(f"--output: cannot write {args.output}: {exc.strerror or exc}") from exc
        if not args.json:
            print(f"wrote {args.output}")
    return 0


def _summary(result: PlanResult, baseline: PlanResult | None, robot: Robot, wall_s: float) -> str:
    deg = result.path_deg
    (s1, s2), (g1, g2) = deg[0], deg[-1]
    p1, p2 = result.peak_deg()
    lines = [
        f"{result.method} path ({degrees_text(s1)}, {degrees_text(s2)}) → "
        f"({degrees_text(g1)}, {degrees_text(g2)}) on the {result.grid.step_deg:g}° grid of {robot.name}",
        f"  moves            {result.moves}, {result.duration_s:.3f} s at "
        f"{robot.limits.velocity_rad_s:g} rad/s",
        f"  ΣW (all nodes)   {result.cost:.6f} N²·m²",
        f"  E (eq. 11)       {result.intermediate_cost:.6f} N²·m² (intermediate nodes only)",
        f"  farthest from θ2 = {degrees_text(s2)}: ({degrees_text(p1)}, {degrees_text(p2)})",
    ]
    if baseline is not None:
        saving = 100.0 * (1.0 - result.cost / baseline.cost) if baseline.cost > 0 else 0.0
        if round(saving, 1) == 0:  # equal to the printed precision (e.g. the same path, one ulp apart)
            change = "the same to 0.1%"
        else:
            change = f"{abs(saving):.1f}% {'less' if saving > 0 else 'more'}"
        lines.append(f"  vs linear        ΣW {baseline.cost:.6f} in {baseline.moves} moves: {change}")
    lines.append(
        f"  search           {result.nodes_expanded} nodes in {result.plan_ms:.2f} ms "
        f"({wall_s * 1e3:.0f} ms with the map)"
    )
    return "\n".join(lines)
