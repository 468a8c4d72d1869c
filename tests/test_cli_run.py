"""End to end: ``armhost run`` over the virtual bus and over a pty, its recording and ``replay``."""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import threading
from importlib import resources
from pathlib import Path
from typing import Any

import can
import numpy as np
import pytest

from firmware_sim.rig import Rig, RigConfig
from host.cli import main
from host.errors import StreamError
from host.experiment import Comparison, Experiment, plan_comparison
from host.grid import Grid
from host.planning import plan
from host.powermap import power_map
from host.streaming import PathSummary, move_to, stream, summarize
from host.trajectory import from_path
from protocol.can_mapping import MAX_NODE_ID, CanReassembler
from protocol.crc import crc16_seed
from protocol.messages import SCHEMA_FINGERPRINT, Setpoint, Telemetry
from protocol.robot import Robot
from protocol.session import HostClient
from protocol.transport import CanTransport

MOVE = ["--start", "0,0", "--goal", "90,0", "--method", "equal-time", "--compare", "linear"]


def run_json(capsys: pytest.CaptureFixture[str], *argv: str) -> dict[str, object]:
    assert main(["run", *argv, "--json"]) == 0
    return json.loads(capsys.readouterr().out)  # type: ignore[no-any-return]


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict[str, object], Path]:
    path = tmp_path_factory.mktemp("rec") / "run.rrd"
    out = subprocess.run(
        [sys.executable, "-m", "host", "run", *MOVE, "--record", str(path), "--json"],
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(out.stdout), path


def test_run_reports_every_path(recorded: tuple[dict[str, object], Path]) -> None:
    doc, _ = recorded
    paths = doc["paths"]
    assert isinstance(paths, list) and [p["method"] for p in paths] == ["equal-time", "linear"]
    for p in paths:
        assert {"method", "energy_j", "copper_loss_j", "duration_s", "max_tracking_error_rad"} <= p.keys()
        assert p["applied"] == p["setpoints"] > 90  # nothing streamed was lost
        assert 0 < p["copper_loss_j"] < p["energy_j"]
        assert p["max_tracking_error_rad"] < np.radians(1.0)
        assert p["duration_s"] == pytest.approx(1.01, abs=0.002)  # equal durations: both 90 moves
    assert isinstance(doc["saving_pct"], float) and 0 < doc["saving_pct"] < 10  # the V-path saves a little
    assert paths[0]["copper_loss_j"] < paths[1]["copper_loss_j"]  # …and its copper loss is what falls


def test_the_default_motion_saves_what_the_model_says_over_one_window(
    capsys: pytest.CaptureFixture[str],
) -> None:
    """The defaults on the paper's move: the energy-optimal motion against the straight line, both
    measured by the analyzer over one window; the saving the model predicted is the one measured,
    every path's prediction within 1% of its measurement, the arm within its tracking bound."""
    doc = run_json(capsys, "--start", "0,0", "--goal", "90,0", "--compare", "linear")
    paths = doc["paths"]
    assert isinstance(paths, list) and [p["method"] for p in paths] == ["optimal", "linear"]
    assert {p["window_s"] for p in paths} == {doc["window_s"]}
    assert doc["window_s"] == pytest.approx(1.25) and doc["deadline_s"] == pytest.approx(
        paths[1]["duration_s"]
    )
    for p in paths:
        assert p["tracking_ok"] is True and p["saturated_s"] == 0.0 and p["arrives_by_deadline"]
        assert abs(p["prediction_error_pct"]) < 1.0, p["method"]
    predicted = 100 * (1 - paths[0]["predicted_energy_j"] / paths[1]["predicted_energy_j"])
    assert doc["saving_pct"] == pytest.approx(predicted, abs=0.5)
    assert doc["saving_pct"] >= 5.0


def test_same_figures_over_a_pty(
    capsys: pytest.CaptureFixture[str], recorded: tuple[dict[str, object], Path]
) -> None:
    doc, _ = recorded
    serial = run_json(capsys, *MOVE, "--transport", "serial")
    assert serial["paths"] == doc["paths"]  # lockstep: the link does not change the simulation


def test_replay_reproduces_the_run_exactly(
    capsys: pytest.CaptureFixture[str], recorded: tuple[dict[str, object], Path]
) -> None:
    doc, path = recorded
    assert main(["replay", str(path), "--json"]) == 0
    replayed = json.loads(capsys.readouterr().out)
    assert replayed["paths"] == doc["paths"] and replayed["saving_pct"] == doc["saving_pct"]
    settings = replayed["settings"]
    assert settings and all(doc[key] == value for key, value in settings.items())  # numbers as numbers


def test_recording_passes_rerun_verify(recorded: tuple[dict[str, object], Path]) -> None:
    _, path = recorded
    rerun = shutil.which("rerun", path=str(Path(sys.executable).parent)) or shutil.which("rerun")
    if rerun is None:
        pytest.skip("the rerun CLI is not installed")
    out = subprocess.run([rerun, "rrd", "verify", str(path)], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr


def test_host_energy_is_the_analyzer_integral(robot: Robot) -> None:
    """The energy the host reports equals the analyzer's WP over the window, which is within the
    analyzer's stated accuracy of the plant's own supply integral."""
    grid = Grid.for_robot(robot, "1")
    result = plan(power_map(robot, grid), grid, (0, 180), (90, 180), "equal-time", velocity_limit_rad_s=2.1)
    traj = from_path(np.radians(result.path_deg), velocity_limit=2.1, acceleration_limit=20.0)
    device, host_link = CanTransport.open(channel="energy-check"), CanTransport.open(channel="energy-check")
    rig = Rig(robot, device, RigConfig(telemetry_ticks=5))
    supply_at: dict[int, float] = {}
    step = rig.step

    def tick() -> None:
        step()
        supply_at[rig.tick] = rig.energy.supply

    client = HostClient(host_link, clock=lambda: rig.tick / 1000, idle=tick, reply_timeout=0.05, retries=20)
    try:
        client.connect()
        client.enable()
        samples = stream(client, traj, method="equal-time", resistance_ohm=robot.actuator.resistance_ohm)
    finally:
        host_link.close()
        device.close()
    summary = summarize(samples)
    # the window's readings: the last at or before the start, the first at or after the window's end
    first = max(int(t) for t in samples.reading_tick if t <= samples.start_tick)
    last = min(int(t) for t in samples.reading_tick if t >= samples.window_end_tick)
    # the reading stamped at tick T covers the plant up to the end of tick T−1's hardware step
    true = supply_at[last] - supply_at[first]
    readings = rig.analyzer.readings
    allowed = sum(0.0005 * abs(r.power_w) + 0.001 * r.power_range_w for r in readings) * 0.05 * 2
    assert abs(summary.energy_j - true) <= allowed, (summary.energy_j, true, allowed)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--acceleration-limit", "0"], "--acceleration-limit"),
        (["--acceleration-limit", "inf"], "--acceleration-limit: must be a finite positive number"),
        # 1e-6 once asked for a 31 GiB box filter, 1e-4 for a 14-hour stream
        (["--acceleration-limit", "1e-4"], "--acceleration-limit: 0.0001 rad/s² would take 21000 s"),
        # the default motion can take it; the straight path every run plans as its baseline cannot
        # (it once said "linear: the arm cannot follow", a motion nobody had asked for)
        (
            ["--acceleration-limit", "1000"],
            "--acceleration-limit: at 1000 rad/s² the motors cannot drive the straight path (linear), which",
        ),
        (["--stream-rate", "0"], "--stream-rate"),
        (["--goal", "200,0"], "--goal"),
        (["--step", "0.01"], "--step: 0.01° makes a 18001 × 36001 grid of 648,054,001 nodes"),
        (["--record", "/nonexistent/dir/x.rrd"], "--record: the directory /nonexistent/dir does not exist"),
        (["--node", "2"], "--node: selects an external controller; needs --serial or a CAN bus"),
        (["--node", "32", "--serial", "/dev/null"], f"--node: must be 0..{MAX_NODE_ID}, got 32"),
        (["--node", "-1", "-i", "virtual", "-c", "x"], f"--node: must be 0..{MAX_NODE_ID}, got -1"),
        (["--log", "/nonexistent/bus.asc"], "--log: the directory /nonexistent"),
        (["-i", "virtual", "-c", "x", "--log", "/nonexistent/bus.asc"], "--log: the directory /nonexistent"),
        (["--log", "bus.unknown"], "--log: No write support"),
        (["-i", "virtual", "-c", "x", "--log", "bus.unknown"], "--log: No write support"),
    ],
)
def test_bad_run_arguments(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch, argv: list[str], message: str
) -> None:
    """Refused with one line before anything is planned or streamed."""

    def never(*args: object, **kwargs: object) -> None:
        raise AssertionError("a motion was streamed")

    monkeypatch.setattr(Experiment, "run", never)
    base = ["--start", "0,0", "--goal", "90,0"]
    if "--goal" in argv:
        base = base[:2]
    assert main(["run", *base, *argv]) == 1
    out, err = capsys.readouterr()
    assert out == "" and err.startswith("error: ") and err.count("\n") == 1 and message in err, err


SHORT = ["--start", "0,0", "--goal", "10,0", "--method", "linear"]


def test_results_are_printed_before_the_recording_is_written(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    """The directory goes away during the run: rerun cannot create the file, the error says so in one
    line naming --record, and the table printed before it keeps every figure."""
    directory = tmp_path / "out"
    directory.mkdir()
    real = Experiment.run

    def run_then_lose_directory(*args: Any, **kwargs: Any) -> Comparison:
        result = real(*args, **kwargs)
        directory.rmdir()
        return result

    monkeypatch.setattr(Experiment, "run", run_then_lose_directory)
    assert main(["run", *SHORT, "--record", str(directory / "x.rrd")]) == 1
    out, err = capsys.readouterr()
    assert re.search(r"^linear\s+10\s+\S+s\s+\S+ J", out, re.M), out
    assert "recording:" not in out
    assert err.startswith(f"error: --record: cannot write {directory / 'x.rrd'}: ") and err.count("\n") == 1


def test_failed_partial_recording_does_not_hide_the_failure(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    """A run fails after one path; recording that path fails too: both are reported in one line,
    the run's failure first."""
    directory = tmp_path / "out"
    directory.mkdir()
    real = Experiment.run

    def one_path_then_fail(*args: Any, **kwargs: Any) -> Comparison:
        real(*args, **kwargs)  # fills `finished` with the finished path
        directory.rmdir()
        raise StreamError("link lost")

    monkeypatch.setattr(Experiment, "run", one_path_then_fail)
    assert main(["run", *SHORT, "--record", str(directory / "x.rrd")]) == 1
    err = capsys.readouterr().err
    assert err.startswith("error: link lost; could not record the 1 finished path: --record: cannot write")
    assert err.count("\n") == 1, err


def test_run_reaches_a_controller_on_another_node(tmp_path: Path) -> None:
    """--node reaches a controller served as node 7; the frames of node 1 would be dropped by it."""
    node = "7"
    device = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "firmware_sim",
            "serve",
            "--serial",
            "pty",
            "--node",
            node,
            "--status-every",
            "0",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert device.stdout is not None
        kind, _, port = device.stdout.readline().strip().partition(": ")
        assert kind == "serial" and port.startswith("/dev/"), (kind, port)
        out = subprocess.run(
            [sys.executable, "-m", "host", "run", *SHORT, "--serial", port, "--node", node, "--json"],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert out.returncode == 0, out.stderr
        (path,) = json.loads(out.stdout)["paths"]
        assert path["method"] == "linear" and path["applied"] == path["setpoints"] > 0
    finally:
        device.send_signal(signal.SIGTERM)
        device.communicate(timeout=10)


class DeviceThread:
    """A controller in a thread of this process on a python-can virtual bus (which reaches no other
    process), paced by the wall clock like ``armsim-device serve``; ``frames`` are the frames it read."""

    def __init__(self, channel: str) -> None:
        from firmware_sim.rig import Pacer
        from protocol.robot import load_robot

        self.transport = CanTransport.open(channel=channel)
        self.frames = can.BufferedReader()
        self.transport.attach(self.frames)
        self.rig = Rig(load_robot(), self.transport, RigConfig())
        self.rig.log_digest = False
        self.pacer = Pacer(self.rig.config.rate_hz, spin=0.0003)  # sleeps: the host thread needs the GIL
        self.stopped = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        k = 0
        while not self.stopped.is_set():
            self.pacer.wait(k)
            self.rig.step()
            k += 1

    def close(self) -> list[can.Message]:
        """Stop; every frame it was sent (Rx), the ones it had not read yet too."""
        self.stopped.set()
        self.thread.join(timeout=10)
        while self.transport.recv(0.05) is not None:
            pass
        self.transport.close()
        return [f for f in iter(lambda: self.frames.get_message(0), None) if f.is_rx]


def sent_by_host(path: Path) -> list[can.Message]:
    return [f for f in can.LogReader(str(path)) if not f.is_rx]


def messages_of(frames: list[can.Message]) -> list[object]:
    reassembler = CanReassembler(crc16_seed(SCHEMA_FINGERPRINT))
    done = (reassembler.feed(f.arbitration_id, bytes(f.data)) for f in frames)
    return [d[1] for d in done if d is not None]


def test_run_on_a_virtual_bus_channel_with_a_bus_log(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    """``-i virtual -c CHANNEL`` reaches a controller on that channel; ``--log`` holds every frame
    the host sent, as the controller received them, and what it answered."""
    channel = f"cli-run-{os.getpid()}"
    log = tmp_path / "bus.asc"
    device = DeviceThread(channel)
    try:
        doc = run_json(capsys, *SHORT, "-i", "virtual", "-c", channel, "--log", str(log))
    finally:
        received = device.close()
    (path,) = doc["paths"]  # type: ignore[misc]
    assert path["applied"] == path["setpoints"] > 0 and doc["transport"] == f"can virtual:{channel}"
    sent = sent_by_host(log)
    assert [(f.arbitration_id, bytes(f.data)) for f in sent] == [
        (f.arbitration_id, bytes(f.data)) for f in received
    ]
    setpoints = [m for m in messages_of(sent) if isinstance(m, Setpoint)]
    assert len(setpoints) >= path["setpoints"]  # the path's, after the move to its start
    answers = messages_of([f for f in can.LogReader(str(log)) if f.is_rx])
    assert any(isinstance(m, Telemetry) for m in answers)


@pytest.mark.parametrize("transport", ["can", "serial"])
def test_bus_log_of_the_in_process_controller(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, transport: str
) -> None:
    """Without an external controller, --log records the in-process link of every motion, on the
    virtual bus and on the pty (its messages as their CAN frames): each setpoint streamed is in it."""
    log = tmp_path / "bus.blf"
    doc = run_json(capsys, *MOVE, "--transport", transport, "--log", str(log))
    setpoints = [m for m in messages_of(sent_by_host(log)) if isinstance(m, Setpoint)]
    assert len(setpoints) == sum(p["setpoints"] for p in doc["paths"])  # type: ignore[attr-defined]
    rx = list(can.LogReader(str(log)))
    assert any(f.is_rx for f in rx) and all(not f.is_extended_id for f in rx)


@pytest.mark.parametrize("source", ["environment", "file"])
def test_run_takes_the_bus_python_cans_configuration_names(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch, tmp_path: Path, source: str
) -> None:
    channel = f"cli-config-{os.getpid()}-{source}"
    for name in list(os.environ):
        if name.startswith("CAN_"):
            monkeypatch.delenv(name)
    monkeypatch.setenv("HOME", str(tmp_path))  # where python-can reads ~/.canrc
    if source == "environment":
        monkeypatch.setenv("CAN_INTERFACE", "virtual")
        monkeypatch.setenv("CAN_CHANNEL", channel)
    else:
        (tmp_path / ".canrc").write_text(f"[default]\ninterface = virtual\nchannel = {channel}\n")
    device = DeviceThread(channel)
    try:
        doc = run_json(capsys, *SHORT, "--can")
    finally:
        device.close()
    (path,) = doc["paths"]  # type: ignore[misc]
    assert path["applied"] == path["setpoints"] > 0 and doc["transport"] == f"can virtual:{channel}"


def test_replay_of_a_bad_file(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    bad = tmp_path / "bad.rrd"
    bad.write_bytes(b"not a recording")
    assert main(["replay", str(bad)]) == 1
    assert capsys.readouterr().err.startswith("error: ")


def measure_linear_after(robot: Robot, idle_ticks: int) -> PathSummary:
    """The linear path streamed to an in-process controller that has run ``idle_ticks`` first."""
    grid = Grid.for_robot(robot, "1")
    vmax = robot.limits.velocity_rad_s
    result = plan(
        power_map(robot, grid),
        grid,
        grid.index_of((0, 0), "start"),
        grid.index_of((90, 0), "goal"),
        "linear",
        velocity_limit_rad_s=vmax,
    )
    traj = from_path(np.radians(result.path_deg), velocity_limit=vmax, acceleration_limit=20.0)
    device, link = CanTransport.open(channel="late-host"), CanTransport.open(channel="late-host")
    try:
        rig = Rig(robot, device, RigConfig(telemetry_ticks=5))
        rig.log_digest = False
        rig.run(idle_ticks)
        client = HostClient(
            link, clock=lambda: rig.tick / 1000, idle=rig.step, reply_timeout=0.05, retries=20
        )
        client.connect()
        client.enable()
        samples = stream(client, traj, method="linear", resistance_ohm=robot.actuator.resistance_ohm)
    finally:
        link.close()
        device.close()
    assert samples.start_tick in set(samples.reading_tick.tolist())  # starts on an analyzer update
    return summarize(samples)


def test_energy_window_does_not_depend_on_when_the_host_comes_in(robot: Robot) -> None:
    # A host comes in at any phase of the analyzer's 50 ms updates; the window it measures over must
    # be the same whole readings, so that two paths (or two runs) compare like with like. Stretching
    # the window to the bracketing readings once made it vary by up to 100 ms, and the saving with it.
    runs = [measure_linear_after(robot, idle) for idle in (0, 13, 27, 41)]
    assert len({r.window_s for r in runs}) == 1
    energies = [r.energy_j for r in runs]
    assert max(energies) - min(energies) < 2e-4 * max(energies)


def test_a_stream_rate_the_device_cannot_follow_is_refused_before_streaming(
    capsys: pytest.CaptureFixture[str],
) -> None:
    """--stream-rate 1 streamed a trajectory the firmware's interpolation could not follow (47.6° of
    error) and reported a saving; now it is refused, with the rate that would do."""
    assert main(["run", *SHORT, "--stream-rate", "1"]) == 1
    out, err = capsys.readouterr()
    assert out == ""
    assert err.startswith("error: --stream-rate: at 1 setpoints/s the device's linear interpolation")
    assert "stream at least" in err and err.count("\n") == 1


def test_a_path_the_arm_did_not_follow_is_not_a_result(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    """m1 = m2 = 0.15 kg: the motors cannot carry the arm. The run says so, reports no saving, and
    exits 3 — it once printed 169° of error and a 'saving', with status 0."""
    text = resources.files("protocol.data").joinpath("paper_arm.toml").read_text("utf-8")
    heavy = tmp_path / "heavy.toml"
    heavy.write_text(text.replace("m1 = 0.012", "m1 = 0.15").replace("m2 = 0.012", "m2 = 0.15"))
    code = main(["run", *MOVE, "--robot", str(heavy), "--json"])
    out, err = capsys.readouterr()
    if code == 1:  # refused before streaming, by the energy model's feasibility check
        assert err.startswith("error: ") and out == ""
        return
    assert code == 3
    doc = json.loads(out)
    assert doc["saving_pct"] is None and doc["copper_saving_pct"] is None
    for path in doc["paths"]:
        assert path["tracking_ok"] is False and path["saturated_s"] > 0
        assert path["max_tracking_error_rad"] > path["tracking_bound_rad"]
    assert err.count("error: ") == 2 and "did not follow its path" in err


def test_an_elbow_accelerating_at_the_limit_follows_within_its_bound(
    capsys: pytest.CaptureFixture[str],
) -> None:
    """The optimal motion of this move (one of the 200-move atlas's) holds the elbow at 20 rad/s²
    for 0.1 s, back-driven: with the velocity estimate's lag left in the law it lagged 1.0° against
    its 0.69° bound and its saving was withheld."""
    code = main(["run", "--start", "129,35", "--goal", "61,151", "--compare", "linear", "--deadline", "1.85",
                 "--json"])  # fmt: skip
    out, err = capsys.readouterr()
    assert code == 0, err
    doc = json.loads(out)
    for path in doc["paths"]:
        assert path["tracking_ok"] is True, path
        assert path["max_tracking_error_rad"] < 0.9 * path["tracking_bound_rad"]
    assert doc["saving_pct"] is not None and doc["saving_pct"] > 0


def test_a_host_that_starts_from_the_reported_pose(robot: Robot) -> None:
    """Holding at θ1 = 0°, its lower limit, the controller reports a pose a little below it (the
    shoulder sags when the brakes release); a host that moves from the reported pose is not refused."""
    device, link = CanTransport.open(channel="reported-pose"), CanTransport.open(channel="reported-pose")
    try:
        rig = Rig(robot, device, RigConfig(telemetry_ticks=5))
        rig.log_digest = False
        client = HostClient(
            link, clock=lambda: rig.tick / 1000, idle=rig.step, reply_timeout=0.05, retries=20
        )
        client.connect()
        client.enable()
        rig.run(200)  # holding
        seen: list[float] = []
        unsubscribe = client.subscribe(
            lambda m: seen.append(m.position[1]) if hasattr(m, "position") else None
        )
        client.wait_until(lambda: len(seen) > 3, timeout=1.0)
        unsubscribe()
        assert min(seen) < 0.0  # below the limit it holds at
        moved = move_to(client, (0.3, 0.0), velocity_limit=2.1, acceleration_limit=20.0)
        assert moved is not None and moved.applied == moved.submitted > 0
    finally:
        link.close()
        device.close()


def test_an_analyzer_over_range_is_reported_not_hidden(robot: Robot) -> None:
    """The analyzer measures peaks up to 3.3 × its range (crest factor 3), so that auto-ranging
    after a long hold in a low range (as an external controller's analyzer is) loses nothing of a
    motion that starts hard; a range fixed too low clips the samples (its peak over-range) and the
    energy is under-read. The host reports the time over range, per path and on the saving,
    instead of passing the low figure on as a saving."""
    from firmware_sim.analyzer import AnalyzerConfig
    from host.energy import window_energy
    from host.optimal import optimal_motion

    grid = Grid.for_robot(robot, "1")
    start, goal = grid.index_of((0, 0), "start"), grid.index_of((90, 0), "goal")
    motion = optimal_motion(robot, grid, power_map(robot, grid), start, goal, acceleration_limit=20.0)
    predicted = window_energy(robot, motion.trajectory, motion.window_s).supply_j
    results = {}
    for name, analyzer in (
        ("default", AnalyzerConfig()),
        ("held low", AnalyzerConfig(current_range=0.05)),  # the range a hold at (0°, 0°) settles in
        ("fixed too low", AnalyzerConfig(current_range=0.02, auto_range=False)),
    ):
        device, link = CanTransport.open(channel=f"range-{name}"), CanTransport.open(channel=f"range-{name}")
        try:
            rig = Rig(robot, device, RigConfig(telemetry_ticks=5, analyzer=analyzer))
            rig.log_digest = False
            client = HostClient(
                link, clock=lambda rig=rig: rig.tick / 1000, idle=rig.step, reply_timeout=0.05
            )
            client.connect()
            client.enable()
            samples = stream(
                client, motion.trajectory, method="optimal", resistance_ohm=robot.actuator.resistance_ohm,
                window_s=motion.window_s,
            )  # fmt: skip
        finally:
            link.close()
            device.close()
        results[name] = summarize(samples)
    for name in ("default", "held low"):
        assert results[name].over_range_s == 0, name
        assert results[name].energy_j == pytest.approx(predicted, rel=0.005), name
    clipped = results["fixed too low"]
    assert clipped.over_range_s >= 0.05 and clipped.to_json()["analyzer_over_range_s"] == clipped.over_range_s
    assert clipped.energy_j < 0.99 * predicted  # what the clipping hides
    assert clipped.copper_loss_j == pytest.approx(results["default"].copper_loss_j, rel=0.01)  # same motion


def run_args(*argv: str) -> argparse.Namespace:
    """``armhost run``'s arguments as its parser reads them."""
    from host.cli import run as run_command

    parser = argparse.ArgumentParser()
    run_command.add_parser(parser.add_subparsers())
    return parser.parse_args(["run", *argv])


def test_a_run_slower_than_real_time_says_how_much(robot: Robot) -> None:
    """It once printed "(0× real time)" for a run slower than real time."""
    from host.cli.run import render
    from host.devices import VirtualController

    args = run_args(*SHORT)
    grid = Grid.for_robot(robot, "1")
    experiment = Experiment(plan_comparison(
        robot, grid, grid.index_of((0, 0), "start"), grid.index_of((10, 0), "goal"), ["linear"],
        acceleration_limit=20.0,
    ))  # fmt: skip
    with VirtualController(robot, "can") as controller:
        comparison = experiment.run(controller)
    for factor, text in ((0.34, "0.34×"), (0.034, "0.034×"), (0.996, "1×"), (4.2, "4×"), (12.6, "13×")):
        slow = dataclasses.replace(comparison, wall_s=comparison.device_s / factor)
        last = render(slow, args).splitlines()[-1]
        assert last.endswith(f"({text} real time)"), (factor, last)


def test_a_controller_that_dies_is_one_error_line(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    """SIGKILL of the controller after the first path: one ``error:`` line, which also says the
    finished path was recorded (it once came with two warnings: the recording, and that the dead
    controller could not be disabled); the recording holds that path."""
    from host.devices import LinkedController
    from host.recording import read_samples

    device = subprocess.Popen(
        [sys.executable, "-m", "firmware_sim", "serve", "--serial", "pty", "--status-every", "0"],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    try:
        assert device.stdout is not None
        port = device.stdout.readline().strip().partition(": ")[2]
        real = LinkedController.run_path
        paths: list[str] = []

        def kill_after_the_first(self: LinkedController, *args: Any, **kwargs: Any) -> Any:
            if paths:
                device.kill()
                device.wait(timeout=10)
            paths.append(kwargs["method"])
            return real(self, *args, **kwargs)

        monkeypatch.setattr(LinkedController, "run_path", kill_after_the_first)
        record = tmp_path / "partial.rrd"
        argv = [*SHORT, "--compare", "equal-time", "--serial", port, "--record", str(record)]
        assert main(["run", *argv]) == 1
    finally:
        device.kill()
        device.communicate(timeout=10)
    out, err = capsys.readouterr()
    assert out == "" and paths == ["linear", "equal-time"]
    assert err.count("\n") == 1 and err.startswith("error: "), err
    assert f"recorded the 1 finished path to {record}" in err, err
    samples, _ = read_samples(record)
    assert [s.method for s in samples] == ["linear"]


def test_a_measurement_far_from_its_prediction_is_not_a_saving(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch, robot: Robot
) -> None:
    """A controller whose board draws 20% more than the host's robot file says (another arm; or a
    second host streaming to the same device, which read 24.8% below its prediction): each path
    measured beyond the model's accuracy is flagged in the table and the JSON, and no saving is
    reported; the run exits 3, as for a path not followed."""
    from host.cli import run as run_command
    from host.devices import VirtualController
    from host.experiment import PREDICTION_BOUND_PCT

    hungry = dataclasses.replace(
        robot, actuator=dataclasses.replace(robot.actuator, quiescent_a=1.2 * robot.actuator.quiescent_a)
    )
    real = VirtualController

    def another_arm(robot: Robot, *args: Any, **kwargs: Any) -> VirtualController:
        return real(hungry, *args, **kwargs)

    monkeypatch.setattr(run_command, "VirtualController", another_arm)
    argv = ["run", "--start", "0,0", "--goal", "10,0", "--method", "equal-time", "--compare", "linear"]
    assert main([*argv, "--json"]) == 3
    doc = json.loads(capsys.readouterr().out)
    assert main(argv) == 3
    out, err = capsys.readouterr()
    assert doc["saving_pct"] is None and doc["copper_saving_pct"] is None
    for path in doc["paths"]:
        assert path["tracking_ok"] is True  # the arm followed; the energy is not this model's
        assert abs(path["prediction_error_pct"]) > PREDICTION_BOUND_PCT
        assert path["prediction_ok"] is False
    rows = [line for line in out.splitlines() if line.startswith(("equal-time", "linear"))]
    assert len(rows) == 2 and all(f"(bound {PREDICTION_BOUND_PCT:g}%)" in row for row in rows), out
    assert all(re.search(r"MEASURED \d+\.\d% ABOVE PREDICTED", row) for row in rows), out
    assert "saving of" not in out
    assert err.count("error: ") == 2 and "no saving is reported" in err, err


def test_a_prediction_within_the_bound_is_ok(capsys: pytest.CaptureFixture[str]) -> None:
    """The flag is the bound, both ways: the default run's paths are within it."""
    from host.experiment import PREDICTION_BOUND_PCT, prediction_ok

    assert prediction_ok(1.0, None) is None
    assert prediction_ok(1.0, 1.0 + PREDICTION_BOUND_PCT / 100 * 0.99) is True
    assert prediction_ok(1.0, 1.0 + PREDICTION_BOUND_PCT / 100 * 1.01) is False
    assert prediction_ok(1.0, 1.0 - PREDICTION_BOUND_PCT / 100 * 1.01) is False
    doc = run_json(capsys, *SHORT)
    assert [p["prediction_ok"] for p in doc["paths"]] == [True]  # type: ignore[index]
