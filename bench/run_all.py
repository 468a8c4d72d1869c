"""Every benchmark of the project in one run, one table: ours, the anchor or physical limit, the ratio.

    python bench/run_all.py [--quick]

``--quick`` shortens each measurement (for a smoke run); the recorded figures use the defaults.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent


def run(script: str, *args: str) -> Any:
    out = subprocess.run(
        [sys.executable, str(HERE / script), *args, "--json"], capture_output=True, text=True, check=True
    )
    return json.loads(out.stdout)


def fuzz(n: int) -> dict[str, float]:
    code = f"from firmware_sim.fuzz import fuzz; r = fuzz({n}); print(r.inputs, len(r.violations), r.seconds)"
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout.split()
    return {"inputs": int(out[0]), "violations": int(out[1]), "seconds": float(out[2])}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args()
    quick = args.quick
    began = time.perf_counter()
    planner = run("bench_planner.py", "--repeats", "3" if quick else "9")
    protocol = {r["what"]: r for r in run("bench_protocol.py", "--seconds", "0.5" if quick else "2")}
    firmware = run("bench_firmware.py", "--seconds", "1" if quick else "5")
    realtime = run("bench_realtime.py", "--seconds", "2" if quick else "10", "--runs", "1" if quick else "3")
    fz = fuzz(20_000 if quick else 1_000_000)
    rows, checks = _rows(planner, protocol, firmware, realtime, fz)
    # --quick shortens the runs these targets are defined over (10 s of pacing, 1M fuzz inputs): their
    # rows are smoke figures, not measurements of the target.
    short = {10, 11, 12} if quick else set()
    table = [
        (*row, "-" if ok is None else "not measured (--quick)" if k in short else "yes" if ok else "NO")
        for k, (row, ok) in enumerate(zip(rows, checks, strict=True))
    ]
    header = ("benchmark", "ours", "anchor / limit", "ratio", "target", "holds")
    widths = [max(len(r[k]) for r in [*table, header]) for k in range(6)]
    for row in (header, *table):
        print("  ".join(cell.ljust(w) for cell, w in zip(row, widths, strict=True)).rstrip())
    missed = [
        row[0] for k, (row, ok) in enumerate(zip(rows, checks, strict=True)) if ok is False and k not in short
    ]
    print(f"(all in {time.perf_counter() - began:.0f} s; machine: {planner['machine']})")
    print("targets not met: " + "; ".join(missed) if missed else "every target met")
    return 0


Row = tuple[str, str, str, str, str]


def _rows(
    planner: dict[str, Any],
    protocol: dict[str, Any],
    firmware: dict[str, Any],
    realtime: dict[str, Any],
    fz: dict[str, Any],
) -> tuple[list[Row], list[bool | None]]:
    """The table's rows (benchmark, ours, anchor or limit, ratio, target) and whether each meets its
    target (``None``: the row has no target)."""
    grid01 = planner["planner_vs_mcp"][0]
    grid1 = planner["planner_vs_mcp"][1]
    codec = protocol["setpoint encode+decode"]
    can_s = protocol["streaming, virtual CAN bus"]
    pty_s = protocol["streaming, pty + serial framing"]
    # Whether each row meets its target, in the order of the rows (None: the row has no target).
    checks: list[bool | None] = [
        grid01["ratio"] <= 0.2,
        grid1["ours_ms"] <= 2.0,
        planner["equal_time_1deg_ms"] <= 20.0,
        planner["armhost_plan_cold_start_ms"] < 1000.0,
        codec["ours"] >= 200_000,
        can_s["ours"] >= 5_000,
        pty_s["ours"] >= 5_000,
        firmware["direct_rtf"] >= 20.0,
        None,
        None,
        realtime["p99_ms"] < 0.5,
        realtime["overruns"] == 0,
        fz["violations"] == 0 and fz["inputs"] >= 1_000_000,
    ]
    rows: list[Row] = [
        (
            "planner exact, 0.1° grid (6.5 M nodes)",
            f"{grid01['ours_ms']:.1f} ms",
            f"MCP {grid01['mcp_ms']:.0f} ms",
            f"{grid01['ratio']:.3f}×",
            "≤ 0.2×",
        ),
        (
            "planner exact, 1° grid",
            f"{grid1['ours_ms']:.2f} ms",
            f"MCP {grid1['mcp_ms']:.1f} ms",
            f"{grid1['ratio']:.3f}×",
            "≤ 2 ms",
        ),
        ("planner equal-time, 1°", f"{planner['equal_time_1deg_ms']:.2f} ms", "-", "-", "≤ 20 ms"),
        ("armhost plan, cold start", f"{planner['armhost_plan_cold_start_ms']:.0f} ms", "-", "-", "< 1 s"),
        ("setpoint encode + decode", f"{codec['ours']:.0f}/s", "-", "-", "≥ 200k/s"),
        (
            "streaming, virtual CAN bus",
            f"{can_s['ours']:.0f}/s",
            f"1 Mbit/s CAN {can_s['limit']:.0f}/s",
            f"{can_s['ours'] / can_s['limit']:.1f}×",
            "≥ 5k/s",
        ),
        (
            "streaming, pty + serial framing",
            f"{pty_s['ours']:.0f}/s",
            f"1 Mbaud UART {pty_s['limit']:.0f}/s",
            f"{pty_s['ours'] / pty_s['limit']:.1f}×",
            "≥ 5k/s",
        ),
    ]
    return [*rows, *_rig_rows(firmware, realtime, fz)], checks


def _rig_rows(firmware: dict[str, Any], realtime: dict[str, Any], fz: dict[str, Any]) -> list[Row]:
    """The rows of the rig: lockstep speed, the ISR's budget, real-time pacing and the fuzzer."""
    return [
        (
            "lockstep, ISR + plant + analyzer",
            f"{firmware['direct_rtf']:.1f}× real time",
            "real time",
            f"{firmware['direct_rtf']:.1f}×",
            "≥ 20×",
        ),
        (
            "lockstep, streaming over virtual CAN",
            f"{firmware['over_can_rtf']:.1f}× real time",
            "real time",
            f"{firmware['over_can_rtf']:.1f}×",
            "-",
        ),
        (
            "ISR cycle budget, Cortex-M4 168 MHz",
            f"{firmware['isr_cycles']} cycles",
            "1 ms tick = 168000",
            f"{firmware['isr_fraction_of_tick']:.2%}",
            "-",
        ),
        (
            f"real-time pacing at 1 kHz, lateness p99 (worst of {realtime['runs']})",
            f"{realtime['p99_ms']:.3f} ms",
            f"bare spin: longest gap {realtime['bare_spin_longest_gap_ms']:.1f} ms",
            "-",
            "< 0.5 ms",
        ),
        (
            f"real-time pacing, overruns (worst of {realtime['runs']})",
            f"{realtime['overruns']} in {realtime['ticks']} ticks, "
            f"{realtime['runs_without_overrun']}/{realtime['runs']} runs with none",
            f"tick work ≤ {realtime['longest_work_ms']:.2f} ms; "
            f"stalls while spinning ≤ {realtime['longest_stall_ms']:.1f} ms",
            "-",
            "0",
        ),
        (
            "fuzz, device receive path",
            f"{fz['inputs']} inputs, {fz['violations']} violations",
            f"{fz['inputs'] / fz['seconds']:.0f} inputs/s",
            "-",
            "≥ 1M, 0 violations",
        ),
    ]


if __name__ == "__main__":
    sys.exit(main())
