"""``armhost plan``: plan one move on the power map and print it."""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from host.arguments import (
    acceleration_limit_of,
    add_acceleration_limit,
    degrees_text,
    grid_for,
    naming_option,
    point_deg,
    pose_index,
    step_deg,
    writable_path,
    write_json_file,
)
from host.baselines import SLOWED
from host.errors import CliError, HostError
from host.grid import MAX_NODES, Grid
from host.optimal import MOTION_METHODS, OPTIMAL, OptimalMotion, optimal_motion
from host.planning import PlanResult, plan
from host.powermap import power_map
from host.trajectory import check_limits
from protocol.robot import Robot, load_robot

__all__ = ["add_parser", "run"]


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    parser = sub.add_parser(
        "plan",
        help="plan the energy-optimal motion, or one of the paper's gravity-map paths",
        description=(
            "Plan START → GOAL. optimal (the default): the motion the energy model says spends least "
            "supply energy arriving by the deadline, measured over the same window as the straight "
            "path — the grid planners' paths as candidates, each timed for least energy, the best "
            "refined; prints the predicted energy and the saving. The paper's grid paths on the "
            "gravity power map W = τ1² + τ2² over the (θ1, θ2) grid, 8-connected, a diagonal move "
            "taking as long as an axial one: exact = minimum ΣW over every node (start and goal "
            "included); paper = the paper's flow chart (stops when the goal enters the open list); "
            "equal-time = minimum ΣW with as many moves as the straight path; linear = the straight "
            "joint path."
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
    parser.add_argument(
        "--method", choices=list(MOTION_METHODS), default=OPTIMAL, help="what to plan (default: optimal)"
    )
    add_acceleration_limit(parser, "the optimal motion")
    parser.add_argument(
        "--deadline",
        type=float,
        default=None,
        metavar="SECONDS",
        help="the optimal motion arrives by then (default: the straight path's duration at the velocity "
        "limit, the paper's baseline)",
    )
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
    args.acceleration_limit = acceleration_limit_of(args, robot)  # the robot file's by default
    grid = grid_for(robot, args.step, args.robot)
    start = pose_index(robot, grid, args.start, "--start")
    goal = pose_index(robot, grid, args.goal, "--goal")
    costs = power_map(robot, grid)
    if args.method == OPTIMAL:
        return _optimal(args, robot, grid, costs, start, goal, began)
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
    _write_output(args, payload)
    return 0


def _write_output(args: argparse.Namespace, payload: dict[str, object]) -> None:
    if args.output:  # after the result is printed: a failure here loses nothing
        try:
            write_json_file(args.output, payload)
        except OSError as exc:
            raise CliError(f"--output: cannot write {args.output}: {exc.strerror or exc}") from exc
        if not args.json:
            print(f"wrote {args.output}")


def _optimal(args: argparse.Namespace, robot: Robot, grid: Grid, costs: np.ndarray, start: tuple[int, int],
             goal: tuple[int, int], began: float) -> int:  # fmt: skip
    check_limits(robot.limits.velocity_rad_s, args.acceleration_limit, what="--acceleration-limit")
    if args.deadline is not None and not args.deadline > 0:
        raise CliError(f"--deadline: must be a positive number of seconds, got {args.deadline:g}")
    try:
        found = optimal_motion(
            robot, grid, costs, start, goal,
            acceleration_limit=args.acceleration_limit, deadline_s=args.deadline,
        )  # fmt: skip
    except HostError as exc:
        raise naming_option(exc) from exc
    traj = found.trajectory
    payload: dict[str, object] = {
        "method": OPTIMAL,
        "robot": robot.name,
        "start_deg": [float(v) for v in grid.degrees_of(np.array([start]))[0]],
        "goal_deg": [float(v) for v in grid.degrees_of(np.array([goal]))[0]],
        "step_deg": grid.step_deg,
        "velocity_limit_rad_s": robot.limits.velocity_rad_s,
        "acceleration_limit_rad_s2": args.acceleration_limit,
        **found.to_json(),
    }
    if args.json:
        print(json.dumps(payload))
    else:
        print(_optimal_summary(found, robot, args.acceleration_limit, time.perf_counter() - began))
    if args.output:
        payload["trajectory"] = {
            "rate_hz": traj.rate_hz,
            "q_rad": traj.q.tolist(),
            "qd_rad_s": traj.qd.tolist(),
            "qdd_rad_s2": traj.qdd.tolist(),
        }
    _write_output(args, payload)
    return 0


def _optimal_summary(found: OptimalMotion, robot: Robot, acceleration_limit: float, wall_s: float) -> str:
    q = np.degrees(found.trajectory.q)
    (s1, s2), (g1, g2) = q[0], q[-1]
    lin, lin_opt = found.baseline_j, found.linear_optimal_j
    if found.holds_still:  # no motion: no duration to meet a deadline with, nothing to compare
        until = f" until the {found.deadline_s:.2f} s deadline" if found.deadline_s > 0 else ""
        duration = f"none: the arm holds ({degrees_text(s1)}, {degrees_text(s2)}){until}"
    else:
        duration = f"{found.trajectory.duration_s:.3f} s, arriving by the {found.deadline_s:.2f} s deadline"
    count = len(found.candidates)
    lines = [
        f"optimal motion ({degrees_text(s1)}, {degrees_text(s2)}) → ({degrees_text(g1)}, "
        f"{degrees_text(g2)}) for {robot.name}, velocity ≤ {robot.limits.velocity_rad_s:g} rad/s, "
        f"acceleration ≤ {acceleration_limit:g} rad/s²",
        f"  path             {found.chosen_text}",
        f"  duration         {duration}",
        f"  supply energy    {found.energy.supply_j:.4f} J predicted over the {found.window_s:.2f} s "
        f"window (copper {found.energy.copper_j:.4f} J)",
    ]
    if not found.holds_still and found.slowed_j is not None:  # the cheaper straight line first
        slowed = (
            f"  vs slowed line   {found.slowed_j:.4f} J slowed uniformly to the deadline: "
            f"{_less(found.energy.supply_j, found.slowed_j)}"
        )
        paper = (
            f"  vs linear        {lin:.4f} J as the paper times it, then holding: "
            f"{_less(found.energy.supply_j, lin)}"
        )
        lines.extend([slowed, paper] if found.baseline == SLOWED else [paper, slowed])
        lines.append(
            f"  vs linear timed  {lin_opt:.4f} J timed optimally: {_less(found.energy.supply_j, lin_opt)}"
        )
    elif not found.holds_still:
        lines.append(
            f"  vs linear        {lin:.4f} J as the paper times it: {_less(found.energy.supply_j, lin)}; "
            f"{lin_opt:.4f} J timed optimally: {_less(found.energy.supply_j, lin_opt)}"
        )
    lines.append(
        f"  planning         {count} candidate{'' if count == 1 else 's'}, {found.newton_steps} Newton "
        f"steps, {found.timings_ms.get('total', 0.0):.0f} ms ({wall_s * 1e3:.0f} ms with the map)"
    )
    return "\n".join(lines)


def _less(value: float, baseline: float) -> str:
    """How ``value`` compares with ``baseline``: "5.0% less", "2.1% more", or "the same to 0.1%"
    (equal to the printed precision: e.g. the same path one ulp apart)."""
    saving = 100.0 * (1.0 - value / baseline) if baseline > 0 else 0.0
    if round(saving, 1) == 0:
        return "the same to 0.1%"
    return f"{abs(saving):.1f}% {'less' if saving > 0 else 'more'}"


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
        change = _less(result.cost, baseline.cost)
        lines.append(f"  vs linear        ΣW {baseline.cost:.6f} in {baseline.moves} moves: {change}")
    lines.append(
        f"  search           {result.nodes_expanded} nodes in {result.plan_ms:.2f} ms "
        f"({wall_s * 1e3:.0f} ms with the map)"
    )
    return "\n".join(lines)
