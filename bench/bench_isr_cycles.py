"""The control ISR's cycle budget, measured: instructions per call of ``fw_controller_isr`` in the
Cortex-M4 image (``make image``), run in the ``unicorn`` emulator, and those instructions priced
in Cortex-M4 cycles at 168 MHz, beside ``firmware_sim/budget.py``'s estimate.

    python bench/bench_isr_cycles.py [--elf build/mps2_an386/firmware.elf] [--json]

Needs the ``bench`` extra's ``unicorn`` and the image's toolchain (binutils' objdump reads the
code). Two runs, each every tick of a real move: the CLI's ``armhost run --start 0,0 --goal 90,0
--compare linear`` motion (planned on the 1° grid, sampled at the 100 Hz stream rate as the host
streams it, each setpoint queued 200 ticks ahead of its target tick), then a hold of 0.3 s;

- ``move``: the move to its end and the hold after it;
- ``fault``: the same move cut at its middle (the fastest point) by a lost host: no setpoint due
  after the middle arrives, the reference extrapolates the last one, and at the middle it is told
  to hold, as the device does on a fault: it decelerates to rest, then holds;
- ``disabled``: 50 ticks with outputs off (no reference), the ISR's other path.

The Python model's rig (plant, motors, encoders) runs beside the emulated ISR and gives it the
encoder counts of each tick; the ISR's outputs (duties, currents, torques, saturation) must equal
the model's every tick, or the bench fails. Instruction counts are exact (what the emulator ran,
condition-failed instructions of IT blocks included, as QEMU's -icount counts them); cycles are
the instruction timings of the Cortex-M4 TRM, low and high ends of its ranges, with zero wait
states (:mod:`thumb` states the mapping).
"""

from __future__ import annotations

import argparse
import json
import struct
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from thumb import Emulator, Image, Run

from firmware_sim.budget import CLOCK_HZ, while_streaming
from firmware_sim.firmware.controller import Controller, from_wire
from firmware_sim.rig import Rig, RigConfig
from host.experiment import plan_comparison
from host.grid import Grid
from protocol.messages import ANGLE, TORQUE, VELOCITY
from protocol.robot import Robot, load_robot

ROOT = Path(__file__).resolve().parents[1]
IMAGE = ROOT / "build" / "mps2_an386" / "firmware.elf"
LEAD_TICKS = 200  # a setpoint is queued this long before its target tick
HOLD_TICKS = 300
DISABLED_TICKS = 50

# struct fw_controller (control.h): k, counts[3], position_q28[3], velocity_q16[3], velocity_q24[3],
# torque_q28[3], current_q24[3], duty_q15[3], saturated: 92 bytes on Thumb
CONTROLLER_SIZE = 92
TORQUE_AT, CURRENT_AT, DUTY_AT, SATURATED_AT = 52, 64, 76, 88
POSITION_AT = 16
SETPOINT = struct.Struct("<q9i4x")  # struct fw_setpoint: target tick, positions, velocities, torques


@dataclass
class Tick:
    tick: int
    run: Run


@dataclass
class Scenario:
    name: str
    ticks: list[Tick]
    mismatches: int

    def worst(self, by: str = "high") -> Tick:
        if by == "instructions":
            return max(self.ticks, key=lambda t: t.run.instructions)
        return max(self.ticks, key=lambda t: t.run.cycles.high)

    def summary(self) -> dict[str, Any]:
        n = len(self.ticks)
        worst = self.worst()
        instructions = [t.run.instructions for t in self.ticks]
        return {
            "ticks": n,
            "mismatches": self.mismatches,
            "instructions_mean": sum(instructions) / n,
            "instructions_max": max(instructions),
            "instructions_max_tick": self.worst("instructions").tick,
            "cycles_mean_low": sum(t.run.cycles.low for t in self.ticks) / n,
            "cycles_mean_high": sum(t.run.cycles.high for t in self.ticks) / n,
            "cycles_max_low": max(t.run.cycles.low for t in self.ticks),
            "cycles_max_high": worst.run.cycles.high,
            "worst_tick": worst.tick,
            "stack_max_bytes": max(t.run.stack for t in self.ticks),
            "worst_kinds": worst.run.kinds,
            "worst_functions": worst.run.functions,
        }


class Firmware:
    """The image's controller and reference, called through the emulator."""

    def __init__(self, emulator: Emulator) -> None:
        self.emu = emu = emulator
        image = emu.image
        size = image.symbols["board_controller"].size
        if size != CONTROLLER_SIZE:
            raise ValueError(
                f"struct fw_controller is {size} bytes in the image, the bench reads {CONTROLLER_SIZE}"
            )
        self.ctl = image.address("board_controller")
        self.ref = image.address("board_reference")
        self.k = image.address("board_constants")
        self.counts = emu.alloc(12)
        self.setpoint = emu.alloc(SETPOINT.size)
        emu.call("fw_controller_init", self.ctl, self.k)
        emu.call("fw_reference_init", self.ref, self.k)

    def prime(self, counts: list[int]) -> None:
        self.emu.write(self.counts, struct.pack("<3i", *counts))
        self.emu.call("fw_controller_prime", self.ctl, self.counts)
        self.emu.call("fw_reference_start_at", self.ref, self.ctl + POSITION_AT)

    def push(self, setpoint: tuple[int, tuple[int, ...], tuple[int, ...], tuple[int, ...]]) -> None:
        tick, p, v, f = setpoint
        self.emu.write(self.setpoint, SETPOINT.pack(tick, *p, *v, *f))
        status = self.emu.call("fw_reference_push", self.ref, self.setpoint).result
        if status != 0:
            raise RuntimeError(f"fw_reference_push refused a setpoint: status {status}")

    def hold(self) -> None:
        self.emu.call("fw_reference_hold", self.ref)

    def isr(self, counts: list[int], active: bool, tick: int) -> Run:
        self.emu.write(self.counts, struct.pack("<3i", *counts))
        run = self.emu.call(
            "fw_controller_isr",
            self.ctl,
            self.counts,
            self.ref if active else 0,
            stack=struct.pack("<q", tick),
        )
        if run.result != 0:
            raise RuntimeError(f"fw_controller_isr refused tick {tick}: status {run.result}")
        return run

    def outputs(self) -> tuple[tuple[int, ...], tuple[int, ...], tuple[int, ...], int]:
        torque = struct.unpack("<3i", self.emu.read(self.ctl + TORQUE_AT, 12))
        current = struct.unpack("<3i", self.emu.read(self.ctl + CURRENT_AT, 12))
        duty = struct.unpack("<3i", self.emu.read(self.ctl + DUTY_AT, 12))
        (saturated,) = struct.unpack("<I", self.emu.read(self.ctl + SATURATED_AT, 4))
        return torque, current, duty, saturated


def fixed(target_tick: int, position: tuple[float, ...], velocity: tuple[float, ...]) -> Any:
    """A setpoint in firmware units, converted as the wire carries it (what the rig does)."""
    return from_wire(
        target_tick,
        tuple(ANGLE.encode(x) for x in position),
        tuple(VELOCITY.encode(x) for x in velocity),
        tuple(TORQUE.encode(0.0) for _ in position),
    )


Planned = tuple[int, tuple[float, float, float], tuple[float, float, float]]  # tick, position, velocity


def the_move(robot: Robot) -> tuple[list[Planned], int]:
    """The linear motion (0°, 0°) → (90°, 0°) as ``armhost run`` plans and streams it: its
    setpoints as (tick from the start, position, velocity), and its length in ticks at 1 kHz."""
    grid = Grid.for_robot(robot, "1")
    plan = plan_comparison(robot, grid, grid.index_of(("0", "0")), grid.index_of(("90", "0")), ["linear"])
    motion = plan.motions[0]
    samples = motion.trajectory.sample(plan.every(motion))
    rate = 1000
    setpoints = [
        (
            round(float(samples.t[k]) * rate),
            (0.0, float(samples.q[k][0]), float(samples.q[k][1])),
            (0.0, float(samples.qd[k][0]), float(samples.qd[k][1])),
        )
        for k in range(len(samples.t))
    ]
    return setpoints, round(motion.trajectory.duration_s * rate)


def run_scenario(
    name: str,
    image: Image,
    robot: Robot,
    setpoints: list[Any],
    length: int,
    *,
    cut: int | None,
    disabled: int = 0,
) -> Scenario:
    """The move's setpoints, streamed from tick 50, run to its end or ``cut`` ticks into it, then
    ``HOLD_TICKS`` more. Cut: no setpoint due after the cut is sent (the host is gone), and at the
    cut the reference is told to hold (the fault), from where the last setpoint's extrapolation
    has taken it. ``disabled``: instead, that many ticks with outputs off."""
    emu = Emulator(image)
    fw = Firmware(emu)
    rig = Rig(robot, None, RigConfig(initial_deg=(0.0, 0.0, 0.0), firmware="python"))
    rig.log_digest = False
    fw.prime(rig.encoders.read(rig.state[:3]))
    ticks: list[Tick] = []
    mismatches = 0
    start = 50
    hold_at = None if cut is None else start + cut
    plan: list[Any] = []
    if disabled:
        end = disabled
    else:
        rig.enable()
        plan = [(start + t, p, v) for t, p, v in setpoints]
        end = start + (cut if cut is not None else length) + HOLD_TICKS
    queued = 0
    for _ in range(end):
        tick = rig.tick
        while (
            queued < len(plan)
            and plan[queued][0] - LEAD_TICKS <= tick
            and (hold_at is None or plan[queued][0] < hold_at)
        ):
            target, p, v = plan[queued]
            sp = fixed(target, p, v)
            rig.reference.push(sp)
            fw.push(sp)
            queued += 1
        counts = rig.encoders.read(rig.state[:3])
        active = rig.enabled
        run = fw.isr(counts, active, tick)
        rig.step()
        c = rig.controller
        assert isinstance(c, Controller)
        expected = (tuple(c.torque), tuple(c.current), tuple(c.duty), c.saturated)
        if fw.outputs() != expected:
            mismatches += 1
        ticks.append(Tick(tick, run))
        if tick + 1 == hold_at:  # between ticks, as the device's main loop does
            rig.reference.hold()
            fw.hold()
    return Scenario(name, ticks, mismatches)


def microseconds(cycles: float) -> float:
    return cycles / CLOCK_HZ * 1e6


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--elf", type=Path, default=None, help=f"the image (default: make image, {IMAGE})")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    elf = args.elf
    if elf is None:
        subprocess.run(
            ["make", "--no-print-directory", "-s", "image"], cwd=ROOT, check=True, stdout=sys.stderr
        )
        elf = IMAGE
    image = Image.read(elf)
    robot = load_robot()
    setpoints, length = the_move(robot)
    scenarios = [
        run_scenario("move", image, robot, setpoints, length, cut=None),
        run_scenario("fault", image, robot, setpoints, length, cut=length // 2),
        run_scenario("disabled", image, robot, setpoints, length, cut=None, disabled=DISABLED_TICKS),
    ]
    estimate = while_streaming(robot)
    tick_cycles = estimate.tick_cycles
    result: dict[str, Any] = {
        "image": str(elf),
        "emulator": "unicorn (instructions per call of fw_controller_isr)",
        "clock_hz": CLOCK_HZ,
        "tick_cycles": tick_cycles,
        "move_ticks": length,
        "scenarios": {s.name: s.summary() for s in scenarios},
        "budget_py_estimate_cycles": estimate.cycles,
    }
    worst = max((s.worst() for s in scenarios), key=lambda t: t.run.cycles.high)
    result["worst_cycles"] = {"low": worst.run.cycles.low, "high": worst.run.cycles.high}
    result["worst_share_of_tick"] = {
        "low": worst.run.cycles.low / tick_cycles,
        "high": worst.run.cycles.high / tick_cycles,
    }
    mismatched = sum(s.mismatches for s in scenarios)
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print(f"image {elf}; the ISR fw_controller_isr under unicorn; cycles at {CLOCK_HZ / 1e6:g} MHz, "
              f"tick {tick_cycles} cycles (1 ms)")  # fmt: skip
        print(f"{'run':<9} {'ticks':>6} {'instr mean':>10} {'instr max':>9} {'cycles mean':>13} "
              f"{'cycles max':>13} {'µs max':>11} {'of tick':>12} {'≠ model':>8}")  # fmt: skip
        for s in scenarios:
            m = s.summary()
            lo, hi = m["cycles_max_low"], m["cycles_max_high"]
            print(
                f"{s.name:<9} {m['ticks']:>6} {m['instructions_mean']:>10.0f} {m['instructions_max']:>9} "
                f"{m['cycles_mean_low']:>6.0f}-{m['cycles_mean_high']:<6.0f} {lo:>6}-{hi:<6} "
                f"{microseconds(lo):>5.1f}-{microseconds(hi):<5.1f} "
                f"{100 * lo / tick_cycles:>5.2f}-{100 * hi / tick_cycles:<5.2f}% {s.mismatches:>8}"
            )
        print(f"worst tick: {worst.run.cycles.low}-{worst.run.cycles.high} cycles "
              f"({100 * worst.run.cycles.high / tick_cycles:.2f}% of the tick at most), "
              f"by kind {worst.run.kinds}")  # fmt: skip
        print(f"worst tick by function (instructions): {worst.run.functions}")
        print(f"stack: at most {max(s.summary()['stack_max_bytes'] for s in scenarios)} bytes per call, "
              "the exception frame and the board's handler not counted")  # fmt: skip
        print(f"budget.py's estimate (while_streaming): {estimate.cycles} cycles, "
              f"{100 * estimate.fraction:.2f}% of the tick")  # fmt: skip
    if mismatched:
        print(
            f"error: the emulated ISR's outputs differ from the Python model's on {mismatched} ticks",
            file=sys.stderr,
        )
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
