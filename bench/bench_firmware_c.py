"""The C firmware's control ISR against the Python model: 10⁷ differential ticks, and its speed.

    python bench/bench_firmware_c.py [--ticks N] [--seed S] [--speed-only | --no-speed] [--json]

Differential: scenarios of :mod:`firmware_sim.firmware.differential` (the test's, with random knobs)
on every actuator preset of the robot file at 100 Hz to 20 kHz and several velocity-filter shifts,
every output of both firmwares compared after every tick; progress on stderr, then the ticks run and
the mismatches (0 expected: a mismatch ends its scenario and is counted, its first few printed).

Speed: the issue's move (``armhost run --start 0,0 --goal 90,0``: its optimal motion, then linear),
setpoints at 100 Hz through the rig's direct API, is run once on the Python model with every call the
rig makes of its firmware recorded (ISR, push, start, hold); the calls are then replayed on each
firmware alone, in one process, timed (ten replays, the best of five): µs per tick of ISR and
reference, C against Python. The replay loop's own cost, measured with an ISR that does nothing, is
shown beside them.
"""

from __future__ import annotations

import argparse
import json
import math
import random
import sys
import time
from collections.abc import Callable
from typing import Any

from firmware_sim.firmware import controller as model
from firmware_sim.firmware.constants import FirmwareConstants, build_constants
from firmware_sim.firmware.differential import Knobs, Mismatch, run_scenario
from firmware_sim.firmware.native import firmware
from firmware_sim.rig import Rig, RigConfig
from protocol.robot import load_robot

SCENARIO_TICKS = 2000
REPEATS = 10  # replays of the move per timing (best of five timings)
RATES = (100, 500, 1000, 4000, 20000)
FILTER_SHIFTS = (0, 2, 5, 8)


def constant_sets() -> list[FirmwareConstants]:
    robot = load_robot()
    return [
        build_constants(
            robot, a, rate_hz=rate, natural_frequency_hz=min(8.0, 0.03 * rate), velocity_filter_shift=shift
        )
        for a in robot.actuators
        for rate in RATES
        for shift in FILTER_SHIFTS
    ]


def differential(ticks: int, seed: int) -> dict[str, Any]:
    rng = random.Random(seed)
    sets = constant_sets()
    done = scenarios = mismatches = 0
    first: list[str] = []
    began = time.perf_counter()
    next_report = 0.0
    while done < ticks:
        k = rng.choice(sets)
        knob = Knobs.pick(lambda name, values: rng.choice(values))
        n = min(SCENARIO_TICKS, ticks - done)
        scenario_seed = rng.getrandbits(32)
        try:
            twins = run_scenario(k, scenario_seed, knob, n)
            done += twins.ticks
        except Mismatch as exc:
            mismatches += 1
            done += n  # counted as run: the scenario ends at its first difference
            if len(first) < 5:
                first.append(f"seed {scenario_seed}, {knob}: {exc}")
        scenarios += 1
        elapsed = time.perf_counter() - began
        if elapsed >= next_report or done >= ticks:
            next_report = elapsed + 10.0
            rate = done / elapsed if elapsed > 0 else 0.0
            eta = (ticks - done) / rate if rate > 0 else math.inf
            print(
                f"\r{done:>11,}/{ticks:,} ticks ({done / ticks:6.1%}), {scenarios:,} scenarios, "
                f"{mismatches} mismatches, {1e6 / rate if rate else 0:.1f} µs/tick, ETA {eta:5.0f} s",
                end="",
                file=sys.stderr,
                flush=True,
            )
    print(file=sys.stderr)
    for line in first:
        print(f"mismatch: {line}", file=sys.stderr)
    return {
        "ticks": done,
        "scenarios": scenarios,
        "mismatches": mismatches,
        "seed": seed,
        "seconds": time.perf_counter() - began,
    }


# --- speed: the same move's firmware calls, replayed on each firmware ----------------------------------

Call = tuple[str, tuple[Any, ...]]


class Recording:
    """Stands between the rig and its Python firmware, writing down every call the rig makes."""

    def __init__(self, inner: Any, log: list[Call], reference: Recording | None = None) -> None:
        self._inner, self._log, self._reference = inner, log, reference

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)

    # the reference's calls
    def start_at(self, position: list[int]) -> None:
        self._log.append(("start_at", (list(position),)))
        self._inner.start_at(position)

    def push(self, sp: model.FixedSetpoint) -> None:
        self._log.append(("push", (sp,)))
        self._inner.push(sp)

    def hold(self) -> None:
        self._log.append(("hold", ()))
        self._inner.hold()

    def update(self, tick: int) -> None:
        self._log.append(("update", (tick,)))
        self._inner.update(tick)

    # the controller's
    def isr(self, counts: list[int], ref: Any, tick: int) -> list[int]:
        self._log.append(("isr", (list(counts), ref is not None, tick)))
        return self._inner.isr(counts, ref._inner if ref is not None else None, tick)


def record_move() -> tuple[FirmwareConstants, list[Call], int]:
    """The firmware calls of the issue's move (optimal, then linear), each from rest at its start."""
    from host.arguments import grid_for, pose_index
    from host.experiment import Experiment, plan_comparison

    robot = load_robot()
    grid = grid_for(robot, None, None)
    experiment = Experiment(
        plan_comparison(
            robot,
            grid,
            pose_index(robot, grid, ("0", "0"), "--start"),
            pose_index(robot, grid, ("90", "0"), "--goal"),
            ["optimal", "linear"],
        )
    )
    log: list[Call] = []
    k: FirmwareConstants | None = None
    ticks = 0
    for motion in experiment.motions:
        trajectory = motion.trajectory
        q0 = trajectory.q[0]
        rig = Rig(robot, None, RigConfig(initial_deg=(0.0, *map(math.degrees, q0)), firmware="python"))
        k = rig.k
        log.append(("prime", (list(rig.encoders.read(rig.state[:3])),)))
        reference = Recording(rig.reference, log)
        rig.reference = reference
        rig.controller = Recording(rig.controller, log, reference)
        rig.enable()
        start, rate = rig.tick + 10, rig.config.rate_hz
        samples = trajectory.sample(max(1, round(trajectory.rate_hz / 100)))
        for n in range(len(samples.t)):
            q, qd = samples.q[n], samples.qd[n]
            rig.command(start + round(samples.t[n] * rate), (0.0, float(q[0]), float(q[1])),
                        (0.0, float(qd[0]), float(qd[1])))  # fmt: skip
        run = round((trajectory.duration_s + 0.25) * rate) + 10
        rig.run(run)
        ticks += run
    assert k is not None
    return k, log, ticks


def replay(
    k: FirmwareConstants, log: list[Call], make: tuple[Callable[..., Any], Callable[..., Any]]
) -> float:
    """Seconds to replay ``log`` on firmware ``make`` = (controller, reference) classes."""
    ctl, ref = make[0](k), make[1](k)
    isr, push, start_at, hold, update, prime = (
        ctl.isr,
        ref.push,
        ref.start_at,
        ref.hold,
        ref.update,
        ctl.prime,
    )
    began = time.perf_counter()
    for name, args in log:
        if name == "isr":
            counts, on, tick = args
            isr(counts, ref if on else None, tick)
        elif name == "push":
            push(args[0])
        elif name == "start_at":
            start_at(args[0])
        elif name == "hold":
            hold()
        elif name == "update":
            update(args[0])
        else:
            ctl, ref = make[0](k), make[1](k)  # each motion's fresh controller
            isr, push, start_at, hold, update, prime = (
                ctl.isr, ref.push, ref.start_at, ref.hold, ref.update, ctl.prime
            )  # fmt: skip
            prime(args[0])
    return time.perf_counter() - began


class Idle:
    """A firmware that does nothing: the replay loop's own cost."""

    def __init__(self, k: FirmwareConstants) -> None:
        pass

    def isr(self, counts: list[int], ref: Any, tick: int) -> list[int]:
        return counts

    def push(self, sp: Any) -> None:
        pass

    def start_at(self, position: Any) -> None:
        pass

    def hold(self) -> None:
        pass

    def update(self, tick: int) -> None:
        pass

    def prime(self, counts: Any) -> None:
        pass


def speed() -> dict[str, Any]:
    k, log, ticks = record_move()
    c, python = firmware("c"), firmware("python")
    firmwares = [
        ("c", (c.controller, c.reference)),
        ("python", (python.controller, python.reference)),
        ("loop", (Idle, Idle)),
    ]
    best: dict[str, float] = {}
    for _ in range(5):  # interleaved, the best of each
        for name, make in firmwares:
            t = sum(replay(k, log, make) for _ in range(REPEATS))
            best[name] = min(best.get(name, math.inf), t)
    us = {name: best[name] / (REPEATS * ticks) * 1e6 for name in best}
    return {
        "ticks": ticks,
        "calls": len(log),
        "c_us_per_tick": us["c"],
        "python_us_per_tick": us["python"],
        "loop_us_per_tick": us["loop"],
        "ratio": best["python"] / best["c"],
        "ratio_without_loop": (best["python"] - best["loop"]) / (best["c"] - best["loop"]),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--ticks", type=int, default=10_000_000, help="differential ticks (default 10⁷)")
    parser.add_argument("--seed", type=int, default=17)
    which = parser.add_mutually_exclusive_group()
    which.add_argument("--speed-only", action="store_true", help="skip the differential run")
    which.add_argument("--no-speed", action="store_true", help="skip the speed run")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    rows: dict[str, Any] = {}
    if not args.no_speed:
        rows["speed"] = speed()
    if not args.speed_only:
        rows["differential"] = differential(args.ticks, args.seed)
    if args.json:
        print(json.dumps(rows))
        return 0 if rows.get("differential", {}).get("mismatches", 0) == 0 else 1
    if "speed" in rows:
        s = rows["speed"]
        print(
            f"ISR + reference on the move 0,0 → 90,0 (optimal and linear, {s['ticks']:,} ticks): "
            f"C {s['c_us_per_tick']:.2f} µs/tick, Python {s['python_us_per_tick']:.1f} µs/tick: "
            f"{s['ratio']:.1f}x ({s['ratio_without_loop']:.1f}x without the replay loop's "
            f"{s['loop_us_per_tick']:.2f} µs)"
        )
    if "differential" in rows:
        d = rows["differential"]
        print(
            f"differential: {d['ticks']:,} ticks in {d['scenarios']:,} scenarios, {d['seconds']:.0f} s "
            f"(seed {d['seed']}): mismatches = {d['mismatches']}"
        )
    return 0 if rows.get("differential", {}).get("mismatches", 0) == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
