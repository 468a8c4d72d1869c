"""Real-time pacing: lateness of the 1 kHz control tick against its deadline, beside what the machine
itself allows — the longest gaps a bare spin loop (no work at all) sees in the same time.

    python bench/bench_realtime.py [--seconds S] [--json]
"""

from __future__ import annotations

import argparse
import json
import sys
import time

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


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    rig = Rig(load_robot(), None)
    rig.enable()
    stats = run_realtime(rig, args.seconds)
    longest, over = bare_spin_gaps(args.seconds)
    doc = {
        "ticks": stats.ticks,
        "p50_ms": stats.p50 * 1e3,
        "p99_ms": stats.p99 * 1e3,
        "max_ms": stats.max * 1e3,
        "overruns": stats.overruns,
        "bare_spin_longest_gap_ms": longest * 1e3,
        "bare_spin_gaps_over_1ms": over,
    }
    if args.json:
        print(json.dumps(doc))
    else:
        print(f"rig at 1 kHz for {args.seconds:g} s: {stats.line()}")
        gaps = f"longest gap {longest * 1e3:.3f} ms, {over} gaps over 1 ms"
        print(f"bare spin loop for {args.seconds:g} s: {gaps}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
