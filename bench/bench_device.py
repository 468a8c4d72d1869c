"""The rig's device side with the C firmware against the Python model, on the same move, in one run.

    python bench/bench_device.py [--repeats N] [--atlas-moves N] [--json]
    python bench/bench_device.py --differential TICKS [--seed S]

The move is the issue's (``armhost run --start 0,0 --goal 90,0 --compare linear``, in process): each
firmware runs it ``--repeats`` times on each link (virtual CAN, and serial over a socket pair), alternating,
and the best run of each is reported. "Device side" is everything the controller does in a tick:

- the C firmware: :meth:`NativeDevice.isr` and :meth:`NativeDevice.main_loop` (the ISR, the link's
  one look, the session, the framing or CAN mapping, Telemetry, the writes) and the analyzer's
  readings handed to it;
- the Python model: the ISR, ``Rig._main_loop`` (DeviceEndpoint, the transport's parsing, Telemetry,
  the encoding, the writes) and ``Rig._publish``.

The plant (arm, motors, analyzer, the current sensor) and the host are outside it. Both sides make
the same link operations (the bench checks; they put the same bytes on the wire, frame for frame:
tests/test_firmware_c_device.py) — python-can's ``VirtualBus`` ``send`` and ``recv`` and its
``Message``, or the socket pair's look, read and write — so the link's own time is given apart: each
run is made twice, once with only the device side timed, once with each link operation timed where
it ran (the timer's own cost, measured on a no-op, taken off) and recorded, and replayed call by call
on a second link of the same kind as a cross-check. "Device side" is the first run's time less the
second's link time, the same for both: the mean of the two sides' measurements of those identical
operations (the ratio with either side's own is printed beside it). Then the atlas's
seconds per move: the first ``--atlas-moves`` moves of ``armhost atlas --seed 1`` (the default
methods and deadline, on CAN) through :func:`host.atlas.engine.move_rows` with each firmware, in one
process, and the rows compared.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
import platform
import sys
import time
from collections.abc import Callable, Iterator
from typing import Any

import can.interfaces.virtual

import firmware_sim.rig as rig_module
from firmware_sim.firmware import native_protocol
from protocol.transport.socketpair import SocketPort, socket_pair

MOVE = ["run", "--start", "0,0", "--goal", "90,0", "--compare", "linear", "--json"]
TIMER_COST = 0.0  # what timing one operation adds to it (timer_cost(), set by main)


def timer_cost() -> float:
    """Seconds a no-op reads as through the operation timer of :meth:`Clock.logged` (best of 5)."""
    clock = Clock()
    clock.depth = 1

    def noop() -> None:
        pass

    timed = clock.logged("none", noop)
    best = math.inf
    for _ in range(5):
        clock.in_situ, clock.operations = 0.0, 0
        for _ in range(100_000):
            timed()
        best = min(best, clock.in_situ / clock.operations)
    return best


class Clock:
    """Seconds spent inside the device side's calls (the plant's ADC reading within them apart),
    and, when ``log`` is given, the link operations they made, in order."""

    def __init__(self, log: list[tuple[str, Any]] | None = None, shadow: LinkShadow | None = None) -> None:
        self.device = 0.0
        self.plant = 0.0
        self.io = 0.0  # the link operations of the device calls, replayed on the shadow link
        self.in_situ = 0.0  # the same operations timed where they ran (a timer's own cost included)
        self.operations = 0
        self.depth = 0
        self.ticks = 0
        self.log = log
        self.shadow = shadow

    def device_call(self, fn: Callable[..., Any]) -> Callable[..., Any]:
        def timed(*args: Any, **kwargs: Any) -> Any:
            if self.depth:
                return fn(*args, **kwargs)
            self.depth += 1
            mark = len(self.log) if self.log is not None else 0
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                self.device += time.perf_counter() - t0
                self.depth -= 1
                if self.shadow is not None and self.log is not None and len(self.log) > mark:
                    self.io += self.shadow.replay(self.log[mark:])

        return timed

    def plant_call(self, fn: Callable[..., Any]) -> Callable[..., Any]:
        def timed(*args: Any, **kwargs: Any) -> Any:
            if self.depth != 1:
                return fn(*args, **kwargs)
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                self.plant += time.perf_counter() - t0

        return timed

    def logged(self, kind: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        """``fn`` with each call the device side makes recorded (the host's are not)."""

        def inner(*args: Any, **kwargs: Any) -> Any:
            if self.depth != 1:
                return fn(*args, **kwargs)
            self.depth += 1
            t0 = time.perf_counter()
            try:
                result = fn(*args, **kwargs)
            finally:
                self.in_situ += time.perf_counter() - t0
                self.operations += 1
                self.depth -= 1
            if self.log is not None:
                self.log.append((kind, _operand(kind, args, result)))
            return result

        return inner


def _operand(kind: str, args: tuple[Any, ...], result: Any) -> Any:
    if kind == "recv":  # what the bus returned
        return None if result is None else (result.arbitration_id, bytes(result.data), result.is_extended_id)
    if kind == "send":
        message = args[1]
        return message.arbitration_id, bytes(message.data)
    if kind == "read":
        return bytes(result)
    if kind == "write":
        return bytes(args[1])
    return result  # in_waiting


@contextlib.contextmanager
def patched(clock: Clock) -> Iterator[None]:
    """Time the device side of every Rig built in the block (see the module doc); with
    ``clock.log``, also record the link operations it makes."""
    saved: list[tuple[Any, str, Any]] = []

    def patch(owner: Any, name: str, wrap: Callable[[Callable[..., Any]], Callable[..., Any]]) -> None:
        original = owner.__dict__[name]
        saved.append((owner, name, original))
        setattr(owner, name, wrap(original))

    init = rig_module.Rig.__init__

    def rig_init(self: rig_module.Rig, *args: Any, **kwargs: Any) -> None:
        init(self, *args, **kwargs)
        if self.device is not None:
            self.device.isr = clock.device_call(self.device.isr)
        else:
            isr = self.controller.isr
            self.controller.isr = clock.device_call(isr)  # type: ignore[method-assign]
        self.step = _counting(self.step, clock)  # type: ignore[method-assign]

    patch(rig_module.Rig, "__init__", lambda _original: rig_init)
    patch(rig_module.Rig, "_main_loop", clock.device_call)
    patch(rig_module.Rig, "_publish", clock.device_call)
    patch(rig_module.Rig, "_adc", clock.plant_call)  # the current sensor: the plant's, on both sides
    patch(native_protocol.NativeDevice, "main_loop", clock.device_call)
    if clock.log is not None:  # the link's own operations: python-can's bus, the socket pair
        patch(can.interfaces.virtual.VirtualBus, "send", lambda f: clock.logged("send", f))
        patch(can.BusABC, "recv", lambda f: clock.logged("recv", f))
        patch(SocketPort, "read", lambda f: clock.logged("read", f))
        patch(SocketPort, "write", lambda f: clock.logged("write", f))
        patch(SocketPort, "in_waiting", lambda prop: property(clock.logged("in_waiting", prop.fget)))
    try:
        yield
    finally:
        for owner, name, original in reversed(saved):
            setattr(owner, name, original)


def _counting(step: Callable[[], None], clock: Clock) -> Callable[[], None]:
    def counted() -> None:
        clock.ticks += 1
        step()

    return counted


class LinkShadow:
    """A second link of the same kind, with a host at its other end, on which the link operations of
    each device call are done again right after it (untimed set-up: the data a read or recv returned
    is put on the link first, what was sent is drained after): the time the device side spent in
    python-can's bus or the socket pair, measured in the run itself."""

    def __init__(self, transport: str) -> None:
        self.transport = transport
        if transport == "can":
            channel = f"bench-device-{time.monotonic_ns()}"
            self.device_bus = can.Bus(interface="virtual", channel=channel)
            self.host_bus = can.Bus(interface="virtual", channel=channel)
        else:
            self.port, self.host = socket_pair()

    def replay(self, ops: list[tuple[str, Any]]) -> float:
        if self.transport == "can":
            for kind, operand in ops:
                if kind == "recv" and operand is not None:
                    arbitration_id, data, extended = operand
                    self.host_bus.send(
                        can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=extended)
                    )
            device, message = self.device_bus, can.Message
            t0 = time.perf_counter()
            for kind, operand in ops:
                if kind == "recv":
                    device.recv(0)
                else:
                    arbitration_id, data = operand
                    device.send(
                        message(arbitration_id=arbitration_id, data=data, is_extended_id=False, check=True)
                    )
            spent = time.perf_counter() - t0
            while self.host_bus.recv(0) is not None:
                pass
            return spent
        incoming = b"".join(operand for kind, operand in ops if kind == "read")
        if incoming:
            self.host.write(incoming)
        port = self.port
        t0 = time.perf_counter()
        for kind, operand in ops:
            if kind == "in_waiting":
                _ = port.in_waiting
            elif kind == "read":
                port.read(len(operand))
            else:
                port.write(operand)
        spent = time.perf_counter() - t0
        while self.host.read(1 << 16):
            pass
        return spent

    def close(self) -> None:
        if self.transport == "can":
            self.device_bus.shutdown()
            self.host_bus.shutdown()
        else:
            self.port.close()
            self.host.close()


def _shape(log: list[tuple[str, Any]]) -> list[tuple[str, Any]]:
    """The operations of ``log`` with their sizes (and identifiers on CAN), not their data."""
    out: list[tuple[str, Any]] = []
    for kind, operand in log:
        if kind in ("recv", "send"):
            out.append((kind, None if operand is None else (operand[0], len(operand[1]))))
        else:
            out.append((kind, operand if kind == "in_waiting" else len(operand)))
    return out


def one_run(firmware: str, transport: str, log: list[tuple[str, Any]] | None = None) -> dict[str, Any]:
    from host.cli import main

    shadow = LinkShadow(transport) if log is not None else None
    clock = Clock(log, shadow)
    out = io.StringIO()
    try:
        with patched(clock), contextlib.redirect_stdout(out):
            began = time.perf_counter()
            code = main([*MOVE, "--firmware", firmware, "--transport", transport])
            wall = time.perf_counter() - began
    finally:
        if shadow is not None:
            shadow.close()
    if code != 0:
        raise SystemExit(f"armhost run failed with {firmware} on {transport}")
    doc = json.loads(out.getvalue())
    return {
        "ticks": clock.ticks,
        "device_s": clock.device - clock.plant,
        "io_s": clock.io,
        "in_situ_s": clock.in_situ - clock.operations * TIMER_COST,
        "wall_s": wall,
        "energies": [(p["method"], p["energy_j"], p["copper_loss_j"], p["setpoints"]) for p in doc["paths"]],
    }


def device_side(repeats: int) -> dict[str, Any]:
    results: dict[str, Any] = {}
    for transport in ("can", "serial"):
        best: dict[str, dict[str, Any]] = {}
        io_s: dict[str, float] = {}
        replayed_s: dict[str, float] = {}
        logs: dict[str, list[tuple[str, Any]]] = {}
        for _ in range(repeats):
            for firmware in ("python", "c"):
                run = one_run(firmware, transport)  # the device side timed, nothing else wrapped
                if firmware not in best or run["device_s"] < best[firmware]["device_s"]:
                    best[firmware] = run
                log: list[tuple[str, Any]] = []  # the same run again: its link operations, timed
                again = one_run(firmware, transport, log)
                if firmware not in io_s or again["in_situ_s"] < io_s[firmware]:
                    io_s[firmware], logs[firmware] = again["in_situ_s"], log
                replayed_s[firmware] = min(replayed_s.get(firmware, math.inf), again["io_s"])
        # the same operations (the host's session number differs by run; the model sends a tick's
        # analyzer reading before its look at the link, the C device after it)
        if sorted(_shape(logs["python"]), key=repr) != sorted(_shape(logs["c"]), key=repr):
            raise SystemExit(f"{transport}: the two device sides made different link operations")
        py, c = best["python"], best["c"]
        if py["energies"] != c["energies"] or py["ticks"] != c["ticks"]:
            raise SystemExit(
                f"{transport}: the firmwares gave different runs: {py['energies']} {c['energies']}"
            )
        ticks = py["ticks"]
        # the link's operations are the same calls on both sides: one cost for them, the mean of the
        # two sides' measurements (each side's own measurement gives the range printed beside it)
        link = (io_s["python"] + io_s["c"]) / 2
        own = {fw: best[fw]["device_s"] - link for fw in best}
        own_range = (
            (best["python"]["device_s"] - io_s["c"]) / (best["c"]["device_s"] - io_s["c"]),
            (best["python"]["device_s"] - io_s["python"]) / (best["c"]["device_s"] - io_s["python"]),
        )
        results[transport] = {
            "ticks": ticks,
            "link_operations": len(logs["c"]),
            "python_us_per_tick": py["device_s"] / ticks * 1e6,
            "c_us_per_tick": c["device_s"] / ticks * 1e6,
            "ratio": py["device_s"] / c["device_s"],
            "python_io_us_per_tick": io_s["python"] / ticks * 1e6,
            "c_io_us_per_tick": io_s["c"] / ticks * 1e6,
            "python_replayed_us_per_tick": replayed_s["python"] / ticks * 1e6,
            "c_replayed_us_per_tick": replayed_s["c"] / ticks * 1e6,
            "timer_cost_us": TIMER_COST * 1e6,
            "python_own_us_per_tick": own["python"] / ticks * 1e6,
            "c_own_us_per_tick": own["c"] / ticks * 1e6,
            "ratio_without_io": own["python"] / own["c"],
            "ratio_without_io_range": sorted(own_range),
            "python_wall_s": py["wall_s"],
            "c_wall_s": c["wall_s"],
        }
    return results


def atlas(moves: int) -> dict[str, Any]:
    from host.atlas.engine import DEFAULT_METHODS, Job, Rig, Settings, move_rows
    from host.atlas.moves import index_moves, sample_moves
    from host.devices import VirtualController
    from host.grid import Grid
    from host.powermap import power_map
    from protocol.robot import load_robot, robot_text

    toml = robot_text(None)
    robot = load_robot()
    grid = Grid.for_robot(robot, None)
    costs = power_map(robot, grid)
    settings = Settings(DEFAULT_METHODS, None, 20.0, 100, "slowest", "can")
    job = Job.of(toml, settings, "bench")
    sample = sample_moves(grid, moves, 1)
    index_moves(robot, grid, sample, "--moves")
    out: dict[str, Any] = {}
    rows: dict[str, list[dict[str, Any]]] = {}
    for firmware in ("python", "c"):
        rig = Rig(robot, grid, costs, VirtualController(robot, "can", firmware=firmware))  # type: ignore[arg-type]
        began = time.perf_counter()
        got: list[dict[str, Any]] = []
        for move in sample:
            got.extend(move_rows(job, rig, move))
        out[f"{firmware}_s_per_move"] = (time.perf_counter() - began) / len(sample)
        rows[firmware] = [{k: v for k, v in r.items() if k not in ("wall_s",)} for r in got]
    out["moves"] = len(sample)
    out["rows_equal"] = rows["python"] == rows["c"]
    return out


def differential(ticks: int, seed: int) -> dict[str, Any]:
    """``ticks`` ticks of :mod:`firmware_sim.twins` scenarios (random knobs, links and presets, 5,000
    ticks each): the C device against the model, every output every tick; progress on stderr."""
    import random

    from firmware_sim.twins import KNOB_CHOICES, Knobs, Mismatch, run_scenario
    from protocol.robot import load_robot

    robot = load_robot()
    rng = random.Random(seed)
    done = scenarios = 0
    mismatches: list[str] = []
    began = time.perf_counter()
    while done < ticks:
        n = min(5000, ticks - done)
        knobs = Knobs(**{name: rng.choice(choices) for name, choices in KNOB_CHOICES.items()})
        link = rng.choice(("serial", "can"))
        actuator = robot.preset(rng.choice([a.name for a in robot.actuators]))
        try:
            run_scenario(robot, link, rng.randrange(2**32), knobs, n, actuator=actuator)
        except Mismatch as exc:
            mismatches.append(str(exc)[:300])
        done += n
        scenarios += 1
        if scenarios % 20 == 0:
            rate = done / (time.perf_counter() - began)
            print(
                f"{done} ticks, {len(mismatches)} mismatches, {rate:.0f} ticks/s", file=sys.stderr, flush=True
            )
    return {"ticks": done, "scenarios": scenarios, "mismatches": len(mismatches), "first": mismatches[:5],
            "seconds": time.perf_counter() - began}  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--repeats", type=int, default=3, help="runs of each firmware on each link (best; 0: skip)"
    )
    parser.add_argument("--atlas-moves", type=int, default=8, help="atlas moves per firmware (0: skip)")
    parser.add_argument(
        "--differential", type=int, default=0, metavar="TICKS",
        help="instead: TICKS ticks of the C device against the model on hostile links (firmware_sim.twins)",
    )  # fmt: skip
    parser.add_argument("--seed", type=int, default=1, help="seed of --differential (default: 1)")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    if not native_protocol.AVAILABLE:
        print("error: the C firmware's extension is not built", file=sys.stderr)
        return 1
    result: dict[str, Any] = {"machine": f"{platform.machine()} {platform.python_version()}"}
    if args.differential:
        d = result["differential"] = differential(args.differential, args.seed)
        if args.json:
            print(json.dumps(result, indent=2))
        else:
            ran = f"{d['ticks']} ticks in {d['scenarios']} scenarios ({d['seconds']:.0f} s)"
            print(f"{ran}: {d['mismatches']} mismatches")
            for line in d["first"]:
                print("mismatch:", line)
        return 1 if d["mismatches"] else 0
    global TIMER_COST
    TIMER_COST = timer_cost()
    result["device"] = device_side(args.repeats) if args.repeats else {}
    if args.atlas_moves:
        result["atlas"] = atlas(args.atlas_moves)
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    for transport, r in result["device"].items():
        print(
            f"{transport:6}: {r['ticks']} ticks; device side (firmware, endpoint, encoding) "
            f"{r['python_own_us_per_tick']:.2f} µs/tick (Python) vs {r['c_own_us_per_tick']:.2f} µs/tick "
            f"(C): {r['ratio_without_io']:.1f}× ({r['ratio_without_io_range'][0]:.1f}–"
            f"{r['ratio_without_io_range'][1]:.1f}× with either side's measure of the link); with the link's "
            f"{r['link_operations']} operations "
            f"({r['python_io_us_per_tick']:.2f} / {r['c_io_us_per_tick']:.2f} µs/tick where they ran; "
            f"{r['python_replayed_us_per_tick']:.2f} / {r['c_replayed_us_per_tick']:.2f} replayed) "
            f"{r['python_us_per_tick']:.2f} vs "
            f"{r['c_us_per_tick']:.2f} µs/tick: {r['ratio']:.1f}×; the whole run {r['python_wall_s']:.2f} s "
            f"vs {r['c_wall_s']:.2f} s"
        )
    if "atlas" in result:
        a = result["atlas"]
        print(
            f"atlas : {a['moves']} moves, {a['python_s_per_move']:.2f} s/move (Python) vs "
            f"{a['c_s_per_move']:.2f} s/move (C); rows equal: {a['rows_equal']}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
