"""Real-time pacing: lateness of the 1 kHz control tick against its deadline, beside what the machine
itself allows — the longest gaps a bare spin loop (no work at all) sees in the same time.

    python bench/bench_realtime.py [--seconds S] [--runs N] [--json]

Each run paces the rig for S seconds and then spins bare for S seconds. A run's overruns are
attributed in the same run: ``longest_work_ms`` is the longest a tick's own work took (the firmware's
share), ``longest_stall_ms`` the longest the process went without the CPU while doing nothing but
read the clock (the machine's share). Overruns with the work under one period are the machine's.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any

from firmware_sim.rig import Rig, run_realtime
from protocol.robot import load_robot


def bare_spin_gaps(seconds: float) -> tuple[float, int]:
    """(longest gap, gaps over 1 ms) between consecutive clock reads of a loop that does nothing."""
    start = last = time.perf_counter()
    longest, over = 0.0, 0
    while last - start < seconds:
        now = time.perf_counter()
        gap = now - last
        if gap > longest:
            longest = gap
        if gap > 0.001:
            over += 1
        last = now
    return longest, over


def one_run(seconds: float) -> dict[str, Any]:
    rig = Rig(load_robot(), None)
    rig.enable()
    stats = run_realtime(rig, seconds)
    longest, over = bare_spin_gaps(seconds)
    return {
        "ticks": stats.ticks,
        "p50_ms": stats.p50 * 1e3,
        "p99_ms": stats.p99 * 1e3,
        "max_ms": stats.max * 1e3,
        "overruns": stats.overruns,
        "longest_work_ms": stats.longest_work * 1e3,
        "longest_stall_ms": stats.longest_stall * 1e3,
        "bare_spin_longest_gap_ms": longest * 1e3,
        "bare_spin_gaps_over_1ms": over,
    }


def summarize(runs: list[dict[str, Any]], seconds: float) -> dict[str, Any]:
    """The worst of every figure over the runs, and how many runs had no overrun."""
    return {
        "runs": len(runs),
        "seconds_per_run": seconds,
        "ticks": runs[0]["ticks"],
        "p50_ms": max(r["p50_ms"] for r in runs),
        "p99_ms": max(r["p99_ms"] for r in runs),
        "max_ms": max(r["max_ms"] for r in runs),
        "overruns": max(r["overruns"] for r in runs),
        "runs_without_overrun": sum(r["overruns"] == 0 for r in runs),
        "longest_work_ms": max(r["longest_work_ms"] for r in runs),
        "longest_stall_ms": max(r["longest_stall_ms"] for r in runs),
        "bare_spin_longest_gap_ms": max(r["bare_spin_longest_gap_ms"] for r in runs),
        "bare_spin_gaps_over_1ms": max(r["bare_spin_gaps_over_1ms"] for r in runs),
        "per_run": runs,
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="length of each run (default: 10)")
    parser.add_argument("--runs", type=int, default=1, help="independent runs (default: 1)")
    parser.add_argument("--json", action="store_true", help="one JSON object on stdout")
    args = parser.parse_args()
    if args.seconds <= 0 or args.runs < 1:
        parser.error("--seconds must be positive and --runs at least 1")
    runs = []
    for i in range(args.runs):
        r = one_run(args.seconds)
        runs.append(r)
        if not args.json:
            print(
                f"run {i + 1}: {r['ticks']} ticks at 1 kHz, lateness p50 {r['p50_ms']:.3f} ms, "
                f"p99 {r['p99_ms']:.3f} ms, max {r['max_ms']:.3f} ms, {r['overruns']} overruns; "
                f"longest tick work {r['longest_work_ms']:.3f} ms, longest stall while spinning "
                f"{r['longest_stall_ms']:.3f} ms; bare spin after it: longest gap "
                f"{r['bare_spin_longest_gap_ms']:.3f} ms, {r['bare_spin_gaps_over_1ms']} gaps over 1 ms",
                flush=True,
            )
    doc = summarize(runs, args.seconds)
    if args.json:
        print(json.dumps(doc))
    elif args.runs > 1:
        print(
            f"worst of {args.runs} runs of {args.seconds:g} s: p99 {doc['p99_ms']:.3f} ms, "
            f"max {doc['max_ms']:.3f} ms, {doc['runs_without_overrun']} of {args.runs} runs without "
            f"overrun; longest tick work {doc['longest_work_ms']:.3f} ms, longest stall "
            f"{doc['longest_stall_ms']:.3f} ms"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
