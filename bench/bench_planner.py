"""Planner benchmark: our ``exact`` against scikit-image's MCP, side by side in one process.

Builds one map per grid, times each solver several times and prints medians and their ratio, and
checks that both return the same cost. Also times ``exact`` and ``equal-time`` at 1°, measures the
peak memory of planning at 0.1° in a fresh process, and the cold-start wall time of
``armhost plan`` at 1°.

    python bench/bench_planner.py [--repeats N] [--json]
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from skimage.graph import MCP

from host.grid import Grid
from host.planning.equal_time import equal_time
from host.planning.search import search
from host.powermap import power_map
from protocol.robot import load_robot


def median_ms(fn: Callable[[], Any], repeats: int) -> tuple[float, Any]:
    times, value = [], None
    for _ in range(repeats):
        began = time.perf_counter()
        value = fn()
        times.append((time.perf_counter() - began) * 1e3)
    return statistics.median(times), value


def mcp_plan(costs: np.ndarray, start: tuple[int, int], goal: tuple[int, int]) -> float:
    mcp = MCP(costs, fully_connected=True)
    cumulative, _ = mcp.find_costs([start], [goal])
    mcp.traceback(goal)
    return float(cumulative[goal])


def peak_memory_mib(step: str) -> float:
    """Peak RSS (VmHWM) of a fresh process that builds the map and plans once (MiB).

    VmHWM, not ru_maxrss: Linux carries ru_maxrss across exec, so a child would report its parent's peak.
    """
    code = (
        "from host.grid import Grid;from host.planning.search import search;"
        "from host.powermap import power_map;from protocol.robot import load_robot;"
        f"r=load_robot();g=Grid.for_robot(r,{step!r});w=power_map(r,g);"
        "search(w,g.index_of(('0','0'),'s'),g.index_of(('90','0'),'g'));"
        "print(next(l.split()[1] for l in open('/proc/self/status') if l.startswith('VmHWM')))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return int(out.stdout) / 1024


def cold_start_ms(repeats: int) -> float:
    script = Path(sys.executable).with_name("armhost")
    times = []
    for _ in range(repeats):
        began = time.perf_counter()
        subprocess.run(
            [str(script), "plan", "--start", "0,0", "--goal", "90,0"], capture_output=True, check=True
        )
        times.append((time.perf_counter() - began) * 1e3)
    return statistics.median(times)


def machine() -> str:
    model = platform.processor() or "unknown CPU"
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            model = next(line.split(":", 1)[1].strip() for line in fh if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    cores = len(os.sched_getaffinity(0))
    return f"{model}, {cores} cores, {platform.machine()}, Python {platform.python_version()}"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5, help="timed runs per solver (default 5)")
    parser.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    args = parser.parse_args()

    robot = load_robot()
    rows: list[dict[str, Any]] = []
    for step in ("0.1", "1"):
        grid = Grid.for_robot(robot, step)
        costs = power_map(robot, grid)
        start, goal = grid.index_of(("0", "0"), "start"), grid.index_of(("90", "0"), "goal")
        ours_ms, (_, ours_cost, expanded) = median_ms(
            functools.partial(search, costs, start, goal), args.repeats
        )
        mcp_ms, mcp_cost = median_ms(functools.partial(mcp_plan, costs, start, goal), args.repeats)
        if not np.isclose(ours_cost, mcp_cost, rtol=1e-9):
            raise SystemExit(f"cost mismatch at {step}°: ours {ours_cost!r}, MCP {mcp_cost!r}")
        rows.append({
            "grid": f"{step}° ({grid.shape[0]}×{grid.shape[1]})", "ours_ms": ours_ms, "mcp_ms": mcp_ms,
            "ratio": ours_ms / mcp_ms, "cost": ours_cost, "nodes_expanded": expanded, "nodes": costs.size,
        })  # fmt: skip
        if step == "1":
            eq_ms, _ = median_ms(functools.partial(equal_time, costs, start, goal), max(args.repeats, 20))
    figures = {
        "machine": machine(),
        "planner_vs_mcp": rows,
        "equal_time_1deg_ms": eq_ms,
        "peak_rss_0.1deg_mib": peak_memory_mib("0.1"),
        "armhost_plan_cold_start_ms": cold_start_ms(3),
    }
    if args.json:
        print(json.dumps(figures))
        return 0
    print(f"machine: {figures['machine']}, {resource.getpagesize()} B pages")
    print(f"{'grid':<22}{'exact (ours)':>14}{'MCP':>12}{'ratio':>9}   {'cost':<12}expanded / nodes")
    for r in rows:
        print(
            f"{r['grid']:<22}{r['ours_ms']:>11.2f} ms{r['mcp_ms']:>9.1f} ms{r['ratio']:>9.3f}   "
            f"{r['cost']:.9f} {r['nodes_expanded']:>9} / {r['nodes']}"
        )
    print(f"equal-time at 1°: {eq_ms:.2f} ms (target ≤ 20 ms); exact at 1° target ≤ 2 ms")
    rss, cold = figures["peak_rss_0.1deg_mib"], figures["armhost_plan_cold_start_ms"]
    print(f"peak RSS, map + exact at 0.1°, fresh process: {rss:.0f} MiB (target < 1024)")
    print(f"armhost plan at 1°, cold start, wall: {cold:.0f} ms (target < 1000)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
