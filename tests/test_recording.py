"""Recordings (host/recording.py): where the data lands on the timelines, Rerun's conventions, and
that ``armhost replay`` either prints what the run printed or fails loudly — flipped bytes, a file
cut short, outputs that cannot be written (real read-only and full file systems, in a mount
namespace of their own), and the web viewer on loopback only."""

from __future__ import annotations

import copy
import itertools
import json
import os
import re
import shutil
import signal
import socket
import struct
import subprocess
import sys
import time
import urllib.request
import uuid
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pytest
import rerun as rr

from host.cli import main
from host.devices import VirtualController
from host.errors import RecordingError
from host.experiment import Comparison, Experiment, plan_comparison
from host.grid import Grid
from host.recording import check_viewer, read_report, read_samples, record, rerun_executable
from host.report import paths_table
from host.streaming import PathSamples
from protocol.robot import Robot

HOST = [sys.executable, "-m", "host"]
SHORT = ["--start", "0,0", "--goal", "10,0", "--method", "linear"]


@pytest.fixture(scope="module")
def comparison(robot: Robot) -> Comparison:
    grid = Grid.for_robot(robot, "1")
    start, goal = grid.index_of(("0", "0"), "start"), grid.index_of(("90", "0"), "goal")
    experiment = Experiment(
        plan_comparison(robot, grid, start, goal, ["equal-time", "linear"], acceleration_limit=20.0)
    )
    with VirtualController(robot) as controller:
        return experiment.run(controller)


@pytest.fixture(scope="module")
def recording(comparison: Comparison, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    path = tmp_path_factory.mktemp("recording") / "run.rrd"
    return path, record(path, comparison)


def chunks(path: Path) -> Iterator[tuple[str, pa.RecordBatch]]:
    """The recording's chunks in stream order, as the SDK's reader gives them."""
    for chunk in rr.chunk.RrdReader(str(path)).stream():
        yield str(chunk.entity_path), chunk.to_record_batch()


def ns(batch: pa.RecordBatch, timeline: str) -> np.ndarray:
    return np.asarray(batch.column(timeline).cast(pa.int64()).to_numpy(), dtype=np.int64)


def method_of(entity: str) -> str | None:
    match = re.match(r"^/(?:paths|events|world/arm)/([^/]+)", entity)
    return match.group(1) if match else None


# --- the timeline ---------------------------------------------------------------------------------


def spans_on_sim_time(path: Path) -> dict[str, tuple[int, int]]:
    spans: dict[str, tuple[int, int]] = {}
    for entity, batch in chunks(path):
        method = method_of(entity)
        if method is None or "sim_time" not in batch.schema.names:
            continue
        t = ns(batch, "sim_time")
        lo, hi = spans.get(method, (int(t.min()), int(t.max())))
        spans[method] = (min(lo, int(t.min())), max(hi, int(t.max())))
    return spans


def test_every_path_lies_on_the_timeline_after_the_one_before(
    recording: tuple[Path, str], comparison: Comparison
) -> None:
    """At sim_time ≥ 0, in the order streamed, not overlapping (the second path once sat at −1.5 s)."""
    path, _ = recording
    spans = spans_on_sim_time(path)
    methods = [s.method for s in comparison.samples]
    assert list(spans) == methods or sorted(spans) == sorted(methods)
    assert all(lo >= 0 for lo, _ in spans.values()), spans
    ordered = [spans[m] for m in methods]
    assert ordered[0][0] == 0  # the run's first sample starts the timeline
    for (_, end), (begin, _) in itertools.pairwise(ordered):
        assert end < begin, spans


def test_sim_time_is_the_controllers_time_within_a_path(
    recording: tuple[Path, str], comparison: Comparison
) -> None:
    """Within a path, sim_time advances exactly as the controller's ticks do (tick / rate)."""
    path, _ = recording
    rate = {s.method: s.rate_hz for s in comparison.samples}
    offsets: dict[str, set[int]] = {}
    for entity, batch in chunks(path):
        method = method_of(entity)
        if method is None or "tick" not in batch.schema.names:
            continue
        ticks = np.asarray(batch.column("tick").to_numpy(), dtype=np.int64)
        offset = ns(batch, "sim_time") - np.round(ticks * 1e9 / rate[method]).astype(np.int64)
        offsets.setdefault(method, set()).update(offset.tolist())
    assert set(offsets) == set(rate) and all(len(v) == 1 for v in offsets.values()), offsets


def test_a_path_on_the_same_controller_keeps_the_real_gap(comparison: Comparison, tmp_path: Path) -> None:
    """Paths streamed to one controller (an external one) keep its clock: the second path's ticks come
    after the first's, and the gap on sim_time is the gap in ticks."""
    second = copy.copy(comparison.samples[1])
    later = 100_000
    for name in ("telemetry_tick", "reading_tick"):
        setattr(second, name, getattr(second, name) + later)
    for name in ("start_tick", "end_tick", "window_end_tick"):
        setattr(second, name, getattr(second, name) + later)
    second.device_events = [  # the controller's own log, at the same controller's later ticks
        re.sub(r"^tick (\d+)", lambda m: f"tick {int(m.group(1)) + later}", line)
        for line in second.device_events
    ]
    shifted = copy.copy(comparison)
    shifted.samples = [comparison.samples[0], second]
    path = tmp_path / "one-controller.rrd"
    record(path, shifted)
    spans = spans_on_sim_time(path)
    first = comparison.samples[0]

    def earliest(s: PathSamples) -> int:
        logged = [int(re.match(r"tick (\d+)", line).group(1)) for line in s.device_events]  # type: ignore[union-attr]
        return min(int(s.telemetry_tick[0]), int(s.reading_tick[0]), s.start_tick, *logged)

    gap_ticks = earliest(second) - earliest(first)
    assert spans[second.method][0] - spans[first.method][0] == round(gap_ticks * 1e9 / first.rate_hz)
    assert read_report(path)[0].summaries == [s for s in comparison.summaries]  # summaries do not move


def test_every_sample_is_on_sim_time_and_tick(recording: tuple[Path, str]) -> None:
    path, _ = recording
    temporal = 0
    for entity, batch in chunks(path):
        names = set(batch.schema.names)
        if not names & {"sim_time", "tick", "log_time"}:
            continue  # static
        temporal += 1
        assert {"sim_time", "tick"} <= names and "log_time" not in names, (entity, names)
        assert pa.types.is_int64(batch.schema.field("tick").type)
        assert pa.types.is_duration(batch.schema.field("sim_time").type)
    assert temporal > 30


# --- Rerun's conventions --------------------------------------------------------------------------


def static_columns(path: Path) -> dict[str, dict[str, Any]]:
    out: dict[str, dict[str, Any]] = {}
    for entity, batch in chunks(path):
        if {"sim_time", "tick"} & set(batch.schema.names):
            continue
        for name in batch.schema.names:
            if not name.startswith("rerun."):
                out.setdefault(entity, {})[name] = batch.column(name)[0].as_py()
    return out


def test_the_arm_is_in_world_with_z_up(recording: tuple[Path, str], comparison: Comparison) -> None:
    path, _ = recording
    static = static_columns(path)
    z_up = [axis.value for axis in rr.ViewCoordinates.RIGHT_HAND_Z_UP.coordinates]  # right, forward, up
    assert static["/world"]["ViewCoordinates:xyz"] == [z_up]
    arm = {entity for entity, batch in chunks(path) if entity.startswith("/world/arm/") and batch.num_rows}
    assert arm == {f"/world/arm/{s.method}" for s in comparison.samples}


def test_every_series_is_named_for_its_method(recording: tuple[Path, str]) -> None:
    """The legend says which method a line is (both methods' lines were once labelled θ1)."""
    path, _ = recording
    static = static_columns(path)
    series = {entity for entity, batch in chunks(path) if "Scalars:scalars" in batch.schema.names}
    assert len(series) == 2 * (5 * 3 + 4)
    names = {}
    for entity in series:
        (name,) = static[entity]["SeriesLines:names"]
        method = entity.split("/")[2]
        assert name.startswith(f"{method} "), (entity, name)
        names[entity] = name
    assert len(set(names.values())) == len(names)  # no two lines share a label
    assert names["/paths/linear/position/θ1"] == "linear θ1"


def test_the_predicted_power_integrates_to_the_predicted_energy(
    comparison: Comparison, recording: tuple[Path, str]
) -> None:
    """The model's supply power, recorded beside the analyzer's, integrates over the window to the
    energy the comparison predicted, and so to within 1% of what the analyzer measured."""
    path, _ = recording
    for motion, predicted, summary in zip(
        comparison.motions, comparison.predicted, comparison.summaries, strict=True
    ):
        times: list[np.ndarray] = []
        values: list[np.ndarray] = []
        for entity, batch in chunks(path):
            if (
                entity == f"/paths/{motion.method}/predicted/power"
                and "Scalars:scalars" in batch.schema.names
            ):
                times.append(ns(batch, "sim_time"))
                values.append(np.concatenate(batch.column("Scalars:scalars").to_pylist()))
        t, w = np.concatenate(times) * 1e-9, np.concatenate(values)
        order = np.argsort(t)
        t, w = t[order], w[order]
        assert t[-1] - t[0] == pytest.approx(comparison.window_s, abs=0.011)
        energy = float(np.sum(0.5 * (w[1:] + w[:-1]) * np.diff(t)))
        assert energy == pytest.approx(predicted.supply_j, rel=0.005), motion.method
        assert energy == pytest.approx(summary.energy_j, rel=0.01), motion.method


def test_every_run_gets_its_own_recording_id(comparison: Comparison, tmp_path: Path) -> None:
    """The same comparison recorded twice: two recordings, which the viewer does not merge."""
    ids = []
    for k in range(2):
        path = tmp_path / f"run{k}.rrd"
        returned = record(path, comparison)
        (store,) = rr.chunk.RrdReader(str(path)).recordings()
        assert store.recording_id == returned == read_samples(path)[1]["recording_id"]
        assert uuid.UUID(returned).version == 4
        ids.append(returned)
    assert ids[0] != ids[1]


def test_settings_are_stored_typed(comparison: Comparison, tmp_path: Path) -> None:
    settings = {**comparison.settings, "partial": True, "note": None, "transport": "serial /dev/pts/3"}
    typed = copy.copy(comparison)
    typed.settings = settings
    path = tmp_path / "typed.rrd"
    record(path, typed)
    stored = next(batch for entity, batch in chunks(path) if entity == "/run/settings")
    kinds = {name: stored.schema.field(name).type.value_type for name in settings}
    assert pa.types.is_floating(kinds["velocity_limit_rad_s"]) and pa.types.is_integer(
        kinds["stream_rate_hz"]
    )
    assert pa.types.is_boolean(kinds["partial"]) and pa.types.is_null(kinds["note"])
    assert pa.types.is_string(kinds["transport"])
    replayed = read_samples(path)[1]["settings"]
    assert replayed == settings
    assert {k: type(v) for k, v in replayed.items()} == {k: type(v) for k, v in settings.items()}
    assert list(replayed) == sorted(settings)  # the order replay prints them in


def text_log(path: Path, method: str) -> list[tuple[int, str, str]]:
    rows: list[tuple[int, str, str]] = []
    for entity, batch in chunks(path):
        if entity == f"/events/{method}":
            ticks = batch.column("tick").to_pylist()
            texts = [t[0] for t in batch.column("TextLog:text").to_pylist()]
            levels = [lv[0] for lv in batch.column("TextLog:level").to_pylist()]
            rows += zip(ticks, levels, texts, strict=True)
    return sorted(rows)


def test_the_text_log_says_what_the_host_saw_at_its_ticks(
    recording: tuple[Path, str], comparison: Comparison
) -> None:
    path, _ = recording
    for s, summary in zip(comparison.samples, comparison.summaries, strict=True):
        events = text_log(path, s.method)

        def at(prefix: str, events: list[tuple[int, str, str]] = events) -> tuple[int, str]:
            (found,) = [(tick, level) for tick, level, text in events if text.startswith(prefix)]
            return found

        assert at("first telemetry")[0] == int(s.telemetry_tick[0])
        assert at("stream starts") == (s.start_tick, "INFO")
        assert at("last setpoint due")[0] == s.end_tick
        assert at("energy window ends") == (s.window_end_tick, "INFO")
        texts = " | ".join(text for _, _, text in events)
        assert f"{s.submitted} setpoints submitted" in texts
        assert f"{s.applied} of {s.submitted} applied" in texts
        assert f"{s.retransmissions} retransmitted" in texts
        assert f"{summary.energy_j:.4f} J supply energy" in texts


def test_the_controllers_own_event_log_is_recorded_at_its_ticks(
    comparison: Comparison, tmp_path: Path
) -> None:
    first = copy.copy(comparison.samples[0])
    first.device_events = [  # what DeviceEndpoint.events holds
        "tick 3: session 7 opened",
        f"tick {first.start_tick + 40}: fault TRACKING: tracking error over the limit",
    ]
    with_log = copy.copy(comparison)
    with_log.samples = [first, *comparison.samples[1:]]
    path = tmp_path / "events.rrd"
    record(path, with_log)
    events = text_log(path, first.method)
    assert (3, "INFO", "controller: session 7 opened") in events
    assert (
        first.start_tick + 40,
        "ERROR",
        "controller: fault TRACKING: tracking error over the limit",
    ) in events
    assert spans_on_sim_time(path)[first.method][0] == 0  # tick 3 is the path's (and run's) first


def test_a_virtual_controllers_event_log_reaches_the_recording(
    comparison: Comparison, recording: tuple[Path, str]
) -> None:
    """The in-process controller's own protocol events (its session opening, the end of the stream)
    are in each path's text log, at the controller's ticks, beside what the host saw."""
    path, _ = recording
    for s in comparison.samples:
        assert s.device_events, s.method
        events = text_log(path, s.method)
        controller = [(tick, text) for tick, _, text in events if text.startswith("controller: ")]
        assert len(controller) == len(s.device_events)
        assert any("session" in text and "opened" in text for _, text in controller), controller
        opened = next(tick for tick, text in controller if "opened" in text)
        assert 0 <= opened <= s.start_tick


# --- replay equals what run printed, or fails loudly ----------------------------------------------


def block_spans(path: Path) -> dict[str, tuple[int, int]]:
    """Byte spans of the blocks replay reads, from the file's own manifest (the SDK's chunk index)."""
    index = rr.chunk.RrdReader(str(path)).store()._chunk_index().to_arrow()
    entities = index.column("chunk_entity_path").to_pylist()
    offsets = index.column("chunk_byte_offset").to_pylist()
    sizes = index.column("chunk_byte_size").to_pylist()
    wanted = re.compile(r"^/run(/settings|/complete)?$|^/paths/[^/]+/samples$")
    return {
        e: (int(o), int(o) + int(n))
        for e, o, n in zip(entities, offsets, sizes, strict=True)
        if wanted.match(e)
    }


def replay(capsys: pytest.CaptureFixture[str], path: Path) -> tuple[int, str, str]:
    code = main(["replay", str(path)])
    out, err = capsys.readouterr()
    return code, out, err


def flipped(source: Path, target: Path, offset: int) -> Path:
    data = bytearray(source.read_bytes())
    data[offset] ^= 0x10
    target.write_bytes(bytes(data))
    return target


def framing(path: Path) -> tuple[list[tuple[int, int]], int]:
    """Rerun's framing of ``path``, read here on its own: after the 12-byte stream header, messages
    of a 16-byte header (kind, payload length: u64 LE) and a payload, up to the End message (kind 0,
    the footer's payload); returns the messages as (header offset, payload length) and the offset
    of the trailer after them."""
    data = path.read_bytes()
    assert data[:4] == b"RRF2"
    messages, at = [], 12
    while True:
        kind, length = struct.unpack_from("<QQ", data, at)
        messages.append((at, length))
        at += 16 + length
        if kind == 0:
            return messages, at


def test_a_flipped_byte_in_any_block_replay_reads_fails_it(
    capsys: pytest.CaptureFixture[str], recording: tuple[Path, str], tmp_path: Path
) -> None:
    """A flipped bit once changed a replayed number with exit 0. Now every flip fails the replay
    with one error line, unless it falls on a byte that carries none of the values (Rerun's own
    framing: the chunk's id, its static flag, padding): then what is read back is checked to be
    exactly what was recorded."""
    path, _ = recording
    recorded = read_samples(path)
    spans = block_spans(path)
    blocks = {"/run", "/run/settings", "/run/complete", "/paths/equal-time/samples", "/paths/linear/samples"}
    assert blocks <= set(spans)
    failed = tried = 0
    for entity, (begin, end) in spans.items():
        count = 12 if entity.endswith("/samples") else 4
        for offset in np.linspace(begin, end - 1, count).astype(int):
            damaged = flipped(path, tmp_path / "flipped.rrd", int(offset))
            code, out, err = replay(capsys, damaged)
            tried += entity.endswith("/samples")
            if code == 0:
                assert same_values(read_samples(damaged), recorded), (entity, offset)
                continue
            failed += entity.endswith("/samples")
            assert code == 1 and out == "", (entity, offset, out)
            assert err.count("\n") == 1, (entity, offset, err)
            assert re.match(r"error: .* is (damaged|cut short)", err), (entity, offset, err)
    assert failed >= 0.75 * tried, (failed, tried)


def same_values(
    a: tuple[list[PathSamples], dict[str, Any]], b: tuple[list[PathSamples], dict[str, Any]]
) -> bool:
    def plain(s: PathSamples) -> dict[str, Any]:
        return {
            k: (v.dtype.str, v.shape, v.tobytes()) if isinstance(v, np.ndarray) else v
            for k, v in vars(s).items()
        }

    return [plain(s) for s in a[0]] == [plain(s) for s in b[0]] and json.dumps(a[1]) == json.dumps(b[1])


def test_a_flipped_byte_anywhere_never_changes_what_replay_prints(
    capsys: pytest.CaptureFixture[str], recording: tuple[Path, str], tmp_path: Path
) -> None:
    path, _ = recording
    code, original, err = replay(capsys, path)
    assert code == 0 and err == ""
    size = path.stat().st_size
    for offset in np.linspace(0, size - 1, 24).astype(int):
        code, out, err = replay(capsys, flipped(path, tmp_path / "flipped.rrd", int(offset)))
        if code == 0:  # the header line names the file
            assert err == "" and out.split("\n", 1)[1] == original.split("\n", 1)[1], offset
        else:
            assert code == 1 and out == "" and err.count("\n") == 1, (offset, code, err)


@pytest.mark.parametrize("cut", [10, 1000, "half"])
def test_a_recording_cut_short_fails_without_sdk_warnings(
    recording: tuple[Path, str], tmp_path: Path, cut: int | str
) -> None:
    """A file cut 10 bytes short once replayed with exit 0, after a Python RerunWarning."""
    path, _ = recording
    data = path.read_bytes()
    short = tmp_path / "short.rrd"
    short.write_bytes(data[: len(data) // 2 if cut == "half" else len(data) - int(cut)])
    done = subprocess.run([*HOST, "replay", str(short)], capture_output=True, text=True, timeout=120)
    assert done.returncode == 1 and done.stdout == ""
    assert done.stderr.count("\n") == 1 and re.match(r"error: .* is (cut short|damaged)", done.stderr), (
        done.stderr
    )


def test_damaged_files_print_nothing_but_the_error(recording: tuple[Path, str], tmp_path: Path) -> None:
    """The CLI as a user runs it (RUST_LOG not set): flipped bytes in the sample blocks and files cut
    short give one ``error:`` line each and nothing of the SDK's (Rust log lines, Python warnings)."""
    path, _ = recording
    data = path.read_bytes()
    files = []
    for entity, (begin, end) in block_spans(path).items():
        if entity.endswith("/samples"):
            for offset in np.linspace(begin + 100, end - 100, 6).astype(int):
                files.append(flipped(path, tmp_path / f"flipped-{offset}.rrd", int(offset)))
    for cut in (10, 5000, len(data) // 3):
        files.append(tmp_path / f"cut-{cut}.rrd")
        files[-1].write_bytes(data[:-cut])
    driver = "import sys; from host.cli import main; print([main(['replay', f]) for f in sys.argv[1:]])"
    done = subprocess.run(
        [sys.executable, "-c", driver, *map(str, files)],
        capture_output=True,
        text=True,
        timeout=300,
        env={k: v for k, v in os.environ.items() if k != "RUST_LOG"},
    )
    codes = json.loads(done.stdout.splitlines()[-1])
    recorded = read_samples(path)
    for damaged, code in zip(files, codes, strict=True):
        if code == 0:  # the flip fell on a byte that carries no value (Rerun's framing of the chunk)
            assert damaged.name.startswith("flipped-"), damaged.name
            assert same_values(read_samples(damaged), recorded), damaged.name
    assert codes.count(1) >= 0.75 * len(files), codes
    errors = done.stderr.splitlines()
    assert len(errors) == codes.count(1) and all(line.startswith("error: ") for line in errors), done.stderr


def test_debug_shows_what_the_sdk_said(recording: tuple[Path, str], tmp_path: Path) -> None:
    """A chunk Rerun cannot decode (its first byte, a Protobuf tag, flipped): ``--debug`` shows what
    Rerun's decoder said. (A file cut short no longer reaches the SDK: the framing check refuses it.)"""
    path, _ = recording
    messages, _ = framing(path)
    at, _ = messages[-2]  # the last chunk before the footer
    damaged = flipped(path, tmp_path / "damaged.rrd", at + 16)
    done = subprocess.run(
        [*HOST, "--debug", "replay", str(damaged)], capture_output=True, text=True, timeout=120
    )
    assert done.returncode != 0 and "note: rerun rrd verify" in done.stderr, done.stderr
    assert "couldn't decode message" in done.stderr, done.stderr


def test_replay_prints_what_the_run_printed(
    capsys: pytest.CaptureFixture[str], recording: tuple[Path, str], comparison: Comparison
) -> None:
    from host.report import report_of

    path, recording_id = recording
    code, out, _ = replay(capsys, path)
    assert code == 0 and out.splitlines()[1:] == paths_table(report_of(comparison))
    assert main(["replay", str(path), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["recording_id"] == recording_id


@pytest.fixture(scope="module")
def small_recording(robot: Robot, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A recording of one short path: few chunks, so that every boundary in it can be tried."""
    grid = Grid.for_robot(robot, "1")
    start, goal = grid.index_of(("0", "0"), "start"), grid.index_of(("10", "0"), "goal")
    experiment = Experiment(plan_comparison(robot, grid, start, goal, ["linear"], acceleration_limit=20.0))
    with VirtualController(robot) as controller:
        comparison = experiment.run(controller)
    path = tmp_path_factory.mktemp("small") / "small.rrd"
    record(path, comparison)
    return path


# The replays of damaged files, in a process of their own that a watchdog kills, the rerun CLI it
# runs included (its process group), when one replay takes longer than REPLAY_LIMIT_S: a hang fails
# the test in seconds instead of stalling it, and a decoder that balloons (one grew to 12 GB in 15 s
# before the fix) stops there. No memory cap here: under one that decoder fails at once, hiding it.
REPLAY_LIMIT_S = 8.0
FLIP_DRIVER = """
import json, os, resource, signal, sys, threading, time
from pathlib import Path
from host.cli import main
source, target, limit = Path(sys.argv[1]), Path(sys.argv[2]), float(sys.argv[4])
original = source.read_bytes()
results = []

def hung(offset):
    print(f"@{offset} did not finish in {limit:g} s", file=sys.stderr, flush=True)
    os.killpg(0, signal.SIGKILL)

for offset in json.loads(sys.argv[3]):
    data = bytearray(original)
    data[offset] ^= 0x5A
    target.write_bytes(bytes(data))
    print(f"@{offset}", file=sys.stderr, flush=True)
    watchdog = threading.Timer(limit, hung, (offset,))
    watchdog.start()
    began = time.monotonic()
    code = main(["replay", str(target), "--json"])
    results.append([offset, code, time.monotonic() - began])
    watchdog.cancel()
peak = {w: resource.getrusage(getattr(resource, w)).ru_maxrss for w in ("RUSAGE_SELF", "RUSAGE_CHILDREN")}
print(json.dumps({"results": results, "peak_kib": peak}))
"""


def replay_flipped(source: Path, offsets: list[int], tmp_path: Path) -> dict[str, Any]:
    """XOR 0x5A into each of ``offsets`` of ``source`` in turn and replay the result (``--json``);
    per offset its exit status, seconds and stderr, and the peak resident memory (KiB) of the
    replaying process and of its children. Fails the test if one replay takes longer than
    :data:`REPLAY_LIMIT_S`."""
    flips = [json.dumps(offsets), str(REPLAY_LIMIT_S)]
    process = subprocess.Popen(
        [sys.executable, "-c", FLIP_DRIVER, str(source), str(tmp_path / "flipped.rrd"), *flips],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,  # the watchdog's process group
        env={k: v for k, v in os.environ.items() if k != "RUST_LOG"},
    )
    try:
        out, err = process.communicate(timeout=REPLAY_LIMIT_S * len(offsets) + 60)
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()
    hung = re.findall(r"^@\d+ did not finish .*$", err, re.M)
    assert not hung and process.returncode == 0, (hung, err[-500:])
    done = json.loads(out.splitlines()[-1])
    said = dict(re.findall(r"^@(\d+)\n((?:(?!@\d+\n).*\n)*)", err, re.M))
    return {
        "results": [
            (offset, code, seconds, said.get(str(offset), "")) for offset, code, seconds in done["results"]
        ],
        "peak_kib": done["peak_kib"],
    }


def assert_bounded(replays: dict[str, Any]) -> None:
    """Nothing grew past 1 GiB: not the replaying process, not the rerun CLI it ran."""
    assert replays["peak_kib"]["RUSAGE_SELF"] < 1 << 20, replays["peak_kib"]
    assert replays["peak_kib"]["RUSAGE_CHILDREN"] < 1 << 20, replays["peak_kib"]


def test_a_damaged_footer_is_refused_within_seconds(small_recording: Path, tmp_path: Path) -> None:
    """Issue 16: a 0x00 byte of the footer (Rerun's manifest of the chunks, the file's last ~1 kB)
    XOR 0x5A made replay hang past 60 s and grow, its decoder 12 GB in 15 s. Each such flip is one
    error line, in seconds, with bounded memory."""
    data = small_recording.read_bytes()
    _, trailer = framing(small_recording)
    offsets = [k for k in range(len(data) - 1024, trailer) if data[k] == 0]
    assert len(offsets) > 20
    replays = replay_flipped(small_recording, offsets, tmp_path)
    assert_bounded(replays)
    for offset, code, _, err in replays["results"]:
        assert code == 1 and err.count("\n") == 1, (offset, code, err)
        assert re.match(r"error: .* is damaged: ", err), (offset, err)


def test_a_flip_at_any_boundary_of_the_framing_is_refused_within_seconds(
    small_recording: Path, tmp_path: Path
) -> None:
    """Every byte of the stream header and of the trailer after the footer, the first and last
    bytes of both fields of every message header and of every payload: a flip there is one error
    line, in seconds, with bounded memory — or, in a payload byte that carries no value, a replay of
    exactly what was recorded."""
    messages, trailer = framing(small_recording)
    size = small_recording.stat().st_size
    framing_bytes = set(range(12)) | set(range(trailer, size))
    payload_bytes = set()
    for at, length in messages:
        framing_bytes |= {at, at + 7, at + 8, at + 15}
        payload_bytes |= {at + 16, at + 15 + length} if length else set()
    replays = replay_flipped(small_recording, sorted(framing_bytes | payload_bytes), tmp_path)
    assert_bounded(replays)
    recorded = read_samples(small_recording)
    data = small_recording.read_bytes()
    passed = []
    for offset, code, _, err in replays["results"]:
        if code == 0:
            passed.append(offset)
            continue
        assert code == 1 and err.count("\n") == 1, (offset, code, err)
        assert re.match(r"error: .* is (damaged|cut short|not a Rerun recording)", err), (offset, err)
    for offset in passed:
        damaged = bytearray(data)
        damaged[offset] ^= 0x5A
        (tmp_path / "passed.rrd").write_bytes(bytes(damaged))
        assert same_values(read_samples(tmp_path / "passed.rrd"), recorded), offset
    # the framing itself (message headers, the trailer) carries the lengths and the footer's CRC:
    # a flip there never passes (the stream header's version bytes are Rerun's to judge)
    assert not [k for k in passed if k in framing_bytes and not 4 <= k < 8], passed


def test_a_file_that_is_not_a_recording_says_so(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    """``armhost replay plan.json`` said the file was damaged."""
    plan = tmp_path / "plan.json"
    assert main(["plan", "--start", "0,0", "--goal", "90,0", "--output", str(plan)]) == 0
    other = tmp_path / "notes.rrd"
    other.write_text("not a recording\n")
    empty = tmp_path / "empty.rrd"
    empty.write_bytes(b"")
    capsys.readouterr()
    for path in (plan, other, empty):
        assert main(["replay", str(path)]) == 1
        out, err = capsys.readouterr()
        assert out == "" and err.count("\n") == 1, err
        assert err.startswith(f"error: {path} is not a Rerun recording"), err


def test_a_file_of_another_kind_is_refused(tmp_path: Path) -> None:
    other = tmp_path / "other.rrd"
    rec = rr.RecordingStream("someone-else", recording_id=str(uuid.uuid4()))
    stream = rr.binary_stream(rec)
    rec.log("points", rr.Points3D([[0.0, 0.0, 0.0]]))
    rec.disconnect()
    other.write_bytes(stream.read() or b"")
    with pytest.raises(RecordingError, match="holds no complete armsim run"):
        read_samples(other)
    with pytest.raises(RecordingError, match="no such file"):
        read_samples(tmp_path / "missing.rrd")


def progress_until(master: int, wanted: Any, timeout_s: float = 60.0) -> str:
    """Read the run's progress from the pty it writes stderr to (``streaming METHOD [###   ] 40%``)
    until ``wanted(methods, percent)`` says so, ``methods`` being those streamed so far in order."""
    import select

    text, deadline = "", time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        ready, _, _ = select.select([master], [], [], 0.5)
        if not ready:
            continue
        try:
            text += os.read(master, 4096).decode(errors="replace")
        except OSError:  # the run ended (EIO): too short for the test
            break
        shown = re.findall(r"streaming (\S+)\s+\[#*\s*\]\s+(\d+)%", text)
        methods = list(dict.fromkeys(m for m, _ in shown))
        if shown and wanted(methods, int(shown[-1][1])):
            return text
    pytest.fail(f"the run never got there; it showed: {text[-300:]!r}")


LONG = ["run", "--start", "0,0", "--goal", "90,0", "--method", "linear", "--compare", "paper"]
LONG += ["--acceleration-limit", "5"]  # two paths of about 2 s each, at a few times real time


@pytest.mark.parametrize("finished", [0, 1])
def test_an_interrupted_run_keeps_its_bus_log_and_its_finished_paths(tmp_path: Path, finished: int) -> None:
    """Issue 16: Ctrl-C during ``run --record X.rrd --log bus.asc`` must not lose the bus log. It
    keeps every frame up to the interrupt, closed as python-can closes it; the paths that finished
    are recorded (a complete recording, marked partial), and with none finished there is no file."""
    import pty

    import can

    target, bus_log = tmp_path / "run.rrd", tmp_path / "bus.asc"
    master, slave = pty.openpty()
    process = subprocess.Popen(
        [*HOST, *LONG, "--record", str(target), "--log", str(bus_log)],
        stdout=subprocess.PIPE,
        stderr=slave,
        text=True,
    )
    os.close(slave)
    try:
        if finished:  # the second path is under way
            progress_until(master, lambda methods, _: len(methods) == 2)
        else:  # a fifth of the first
            progress_until(master, lambda methods, percent: len(methods) == 1 and percent >= 20)
        process.send_signal(signal.SIGINT)
        out, _ = process.communicate(timeout=60)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    err = ""
    try:
        while True:
            chunk = os.read(master, 4096)
            if not chunk:
                break
            err += chunk.decode(errors="replace")
    except OSError:  # EIO: the run has closed its end
        pass
    os.close(master)
    assert process.returncode == 130 and out == "", (out, err)
    assert err.rstrip().endswith("error: interrupted"), err
    frames = list(can.LogReader(str(bus_log)))
    assert len(frames) > 100 and bus_log.read_text().rstrip().endswith("End TriggerBlock")
    if finished:
        assert f"warning: recorded the 1 finished path to {target}" in err, err
        samples, run = read_samples(target)
        assert len(samples) == 1 and run["settings"]["partial"] is True
    else:
        assert not target.exists(), err
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        ["bus.asc", *(["run.rrd"] if finished else [])]
    )


# --- outputs that cannot be written ---------------------------------------------------------------

OUTPUTS = [
    (["plan", "--start", "0,0", "--goal", "90,0", "--output"], "x.json", "--output"),
    (["run", *SHORT, "--record"], "x.rrd", "--record"),
    (["run", *SHORT, "--log"], "bus.asc", "--log"),
    (["run", *SHORT, "-i", "virtual", "-c", "nobody", "--log"], "bus.asc", "--log"),
    (["reproduce", "--figures"], "figures", "--figures"),
]


@pytest.mark.parametrize(("argv", "name", "option"), OUTPUTS)
def test_an_output_in_proc_is_refused_before_the_work(
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
    argv: list[str],
    name: str,
    option: str,
) -> None:
    """/proc takes no files, also from root (for whom os.access says yes)."""

    def never(*args: object, **kwargs: object) -> None:
        raise AssertionError("the work was started")

    monkeypatch.setattr(Experiment, "run", never)
    assert main([*argv, f"/proc/{name}"]) == 1
    out, err = capsys.readouterr()
    assert out == "" and err.count("\n") == 1 and err.startswith(f"error: {option}: "), err
    assert "/proc" in err


def in_mount_namespace(script: str, tmp_path: Path) -> str:
    """Run ``script`` (sh) in a user and mount namespace of its own, where it can mount tmpfs file
    systems that no one else sees; skips the test where the kernel does not allow one."""
    unshare = shutil.which("unshare")
    if unshare is None:
        pytest.skip("unshare (util-linux) is not installed")
    probe = subprocess.run(
        [unshare, "-r", "-m", "sh", "-c", f"mount -t tmpfs tmpfs {tmp_path}"], capture_output=True
    )
    if probe.returncode != 0:
        pytest.skip(f"no mount namespace here: {probe.stderr.decode(errors='replace').strip()}")
    done = subprocess.run(
        [unshare, "-r", "-m", "sh", "-e", "-c", script],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=tmp_path,
        env={k: v for k, v in os.environ.items() if k != "RUST_LOG"},
    )
    assert done.returncode == 0, done.stderr
    return done.stdout


def armhost_lines(argv: list[str]) -> str:
    """sh lines that run armhost with ``argv`` and print its exit status, stdout and stderr as JSON."""
    command = " ".join(f"'{a}'" for a in [*HOST, *argv])
    return (
        f"set +e; {command} >out.txt 2>err.txt; code=$?; set -e\n"
        f'{sys.executable} -c \'import json,sys; print(json.dumps([int(sys.argv[1]), open("out.txt").read(), '
        f'open("err.txt").read()]))\' $code\n'
    )


def test_full_and_read_only_file_systems_are_refused_before_the_work(tmp_path: Path) -> None:
    """Every output option, on a full tmpfs and on a read-only one: one error line naming the option,
    nothing done (once: Rerun's own ERROR/WARN lines and a late error after the whole run)."""
    script = "mkdir -p full ro\nmount -t tmpfs -o size=256k tmpfs full\nmount -t tmpfs -o ro tmpfs ro\n"
    script += "dd if=/dev/zero of=full/filler bs=4k 2>/dev/null || true\n"
    cases = [(argv, f"{where}/{name}", option) for argv, name, option in OUTPUTS for where in ("full", "ro")]
    for argv, target, _ in cases:
        script += armhost_lines([*argv, str(tmp_path / target)])
    results = [json.loads(line) for line in in_mount_namespace(script, tmp_path).splitlines()]
    assert len(results) == len(cases)
    for (code, out, err), (_, target, option) in zip(results, cases, strict=True):
        reason = "No space left on device" if target.startswith("full") else "Read-only file system"
        assert code == 1 and out == "", (target, code, out, err)
        assert err.count("\n") == 1 and err.startswith(f"error: {option}: ") and reason in err, (target, err)


def test_a_disk_that_fills_during_the_run_costs_one_error_line(tmp_path: Path) -> None:
    """Room for the check but not for the recording: the results are printed, then one error line;
    no SDK log line, no partial file."""
    script = "mkdir -p small\nmount -t tmpfs -o size=64k tmpfs small\n"
    script += armhost_lines(["run", *SHORT, "--record", str(tmp_path / "small" / "x.rrd")])
    script += "ls -A small | tr '\\n' ' '; echo\n"
    lines = in_mount_namespace(script, tmp_path).splitlines()
    code, out, err = json.loads(lines[0])
    assert code == 1 and re.search(r"^linear\s+10\s", out, re.M), (out, err)
    assert (
        err == f"error: --record: cannot write {tmp_path / 'small' / 'x.rrd'}: No space left on device\n"
    ), err
    assert lines[1].strip() == ""  # nothing left behind


# --- viewing --------------------------------------------------------------------------------------


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def listeners(port: int) -> set[str]:
    """The local addresses listening on ``port`` (from /proc/net/tcp and tcp6, hex as the kernel has it)."""
    found = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for line in Path(table).read_text().splitlines()[1:]:
            local, state = line.split()[1], line.split()[3]
            address, _, hex_port = local.partition(":")
            if state == "0A" and int(hex_port, 16) == port:  # LISTEN
                found.add(address)
    return found


@pytest.mark.skipif(not Path("/proc/net/tcp").exists(), reason="needs Linux's /proc/net/tcp")
def test_replay_serves_the_web_viewer_on_loopback_only(recording: tuple[Path, str]) -> None:
    path, _ = recording
    web, grpc = free_port(), free_port()
    server = subprocess.Popen(
        [*HOST, "replay", str(path), "--serve", "--web-port", str(web), "--grpc-port", str(grpc)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert server.stdout is not None
        lines: list[str] = []
        while not lines or not (lines[-1].startswith("serving") or lines[-1] == ""):
            lines.append(server.stdout.readline())  # the header, the table, then the URL
        serving = lines[-1]
        assert serving.startswith(f"serving {path} at http://127.0.0.1:{web}/?url=rerun%2Bhttp"), lines
        with urllib.request.urlopen(f"http://127.0.0.1:{web}/", timeout=30) as page:
            assert page.status == 200 and b"<html" in page.read(2000).lower()
        assert listeners(web) == {"0100007F"} and listeners(grpc) == {"0100007F"}  # 127.0.0.1 only
    finally:
        server.send_signal(signal.SIGINT)
        _, err = server.communicate(timeout=60)
    assert server.returncode == 0 and err == "", err  # Ctrl-C is how the help says to stop it
    assert not listeners(web) and not listeners(grpc)


def test_serve_refuses_a_port_in_use_before_reading(
    capsys: pytest.CaptureFixture[str], recording: tuple[Path, str]
) -> None:
    path, _ = recording
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        assert main(["replay", str(path), "--serve", "--web-port", str(port)]) == 1
    out, err = capsys.readouterr()
    assert out == "" and err == f"error: port {port} on 127.0.0.1 is in use (Address already in use)\n"


def test_record_sends_the_run_to_a_viewer(comparison: Comparison, tmp_path: Path) -> None:
    """``record(…, connect=URL)``: the recording reaches a Rerun server (here the CLI saving what it
    receives) under the same recording id."""
    port = free_port()
    saved = tmp_path / "received.rrd"
    server = subprocess.Popen(
        [
            rerun_executable(),
            "--serve-grpc",
            "--bind",
            "127.0.0.1",
            "--port",
            str(port),
            "--save",
            str(saved),
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env={**os.environ, "RUST_LOG": "off"},
    )
    try:
        deadline = time.monotonic() + 60
        while not listeners(port):
            assert server.poll() is None and time.monotonic() < deadline
            time.sleep(0.1)
        recording_id = record(None, comparison, connect=f"rerun+http://127.0.0.1:{port}/proxy")
        wanted = {f"/paths/{s.method}/samples" for s in comparison.samples} | {"/run", "/run/complete"}
        deadline = time.monotonic() + 60
        ids: list[str] = []
        received: set[str] = set()
        while not (wanted <= received) and time.monotonic() < deadline:
            time.sleep(0.2)  # the server writes what it receives as it comes: read until it is all there
            if not saved.exists():
                continue
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # the server's file has no footer yet
                try:
                    reader = rr.chunk.RrdReader(str(saved))
                    ids = [r.recording_id for r in reader.recordings()]
                    received = {str(c.entity_path) for c in reader.stream()}
                except Exception:  # a chunk half written: read again
                    continue
    finally:
        server.send_signal(signal.SIGINT)
        server.wait(timeout=30)
    assert ids == [recording_id]
    assert wanted <= received


def test_an_unreachable_viewer_is_one_error(comparison: Comparison) -> None:
    url = f"rerun+http://127.0.0.1:{free_port()}/proxy"
    with pytest.raises(RecordingError, match=f"no Rerun viewer at {re.escape(url)}"):
        check_viewer(url)  # what a command calls before the work
    with pytest.raises(RecordingError, match="no Rerun viewer at"):
        record(None, comparison, connect=url)
    with pytest.raises(RecordingError, match="is not a Rerun gRPC URL"):
        check_viewer("http://127.0.0.1:9876")
