"""The Rerun export of a run: the timelines, the arm in 3D, the energy map, the time series and event
logs, and the blocks of :mod:`host.recording.blocks`, encoded in memory and written atomically
(:func:`record`, :func:`encode`), or sent to a viewer."""

from __future__ import annotations

import contextlib
import re
import uuid
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from host.errors import HostError, RecordingError
from host.files import write_atomically
from host.streaming import PathSamples, summarize

if TYPE_CHECKING:
    from host.experiment import Comparison
    from host.trajectory import Trajectory
    from protocol.robot import Robot
from host.recording.blocks import (
    FORMAT,
    Block,
    arrow_of,
    block_digest,
    chain_digest,
    prefixed,
    sample_block,
    settings_block,
)
from host.recording.viewer import check_viewer

APPLICATION_ID = "armsim"
PATH_GAP_S = 0.25  # between paths streamed to different controllers, on sim_time (s)
FLUSH_TIMEOUT_S = 60.0  # the SDK's in-memory encoder has this long to finish (s)
SEND_TIMEOUT_S = 30.0  # a viewer has this long to take the whole recording (s)
ARM_RATE_HZ = 50.0  # poses of the 3D arm per second of sim_time

JOINTS = ("θ0", "θ1", "θ2")
# Text log levels, as the viewer colours them.
INFO, WARN, ERROR = (
    str(level) for level in (rr.TextLogLevel.INFO, rr.TextLogLevel.WARN, rr.TextLogLevel.ERROR)
)
_COLOURS = [(255, 80, 80), (80, 200, 255), (255, 220, 60), (160, 255, 120)]


def record(path: str | Path | None, result: Comparison, *, connect: str | None = None) -> str:
    """Write ``result`` as a Rerun recording to ``path`` (if given) and, with ``connect``, send it
    to the Rerun viewer or server listening at that gRPC URL (``rerun+http://127.0.0.1:9876/proxy``);
    returns the recording id, a fresh UUID.

    The file is written to a temporary file beside ``path`` and renamed to it only when complete:
    whatever stops the writing (an error, Ctrl-C, a full disk), no partial file is left at ``path``,
    and an existing file there is replaced only by a complete one. Raises :class:`RecordingError` if
    there is nothing to record, the file cannot be written or the viewer cannot be reached.
    """
    if not result.samples:
        raise RecordingError("nothing to record: no path finished")
    recording_id = str(uuid.uuid4())
    if path is not None:
        data = encode(result, recording_id)
        try:
            write_atomically(path, data)
        except OSError as exc:
            raise RecordingError(f"cannot write {path}: {exc.strerror or exc}") from exc
    if connect is not None:
        _send(connect, result, recording_id)
    return recording_id


def encode(result: Comparison, recording_id: str) -> bytes:
    """``result`` as the bytes of an ``.rrd`` file (recording ``recording_id``, blueprint embedded,
    Rerun's footer at the end)."""
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id)
    stream = rr.binary_stream(rec)
    try:
        with _strict():
            _log_recording(rec, result, recording_id, FLUSH_TIMEOUT_S)
        rec.disconnect()  # ends the stream: Rerun's footer
        data = stream.read(flush=True, flush_timeout_sec=FLUSH_TIMEOUT_S)
    except RuntimeError as exc:  # the SDK's encoder failed or timed out
        raise RecordingError(f"cannot encode the recording: {exc}") from exc
    finally:
        rec.disconnect()
    if not data:
        raise RecordingError("cannot encode the recording: the Rerun SDK produced no data")
    return data


def _send(url: str, result: Comparison, recording_id: str) -> None:
    check_viewer(url)
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id)
    try:
        try:
            rec.connect_grpc(url)
        except ValueError as exc:  # not a rerun+http(s)://…/proxy URL
            raise RecordingError(f"cannot send the recording to {url}: {exc}") from exc
        with _strict():
            _log_recording(rec, result, recording_id, SEND_TIMEOUT_S)
        rec.flush(timeout_sec=SEND_TIMEOUT_S)
    except RuntimeError as exc:  # unreachable, or the connection failed
        raise RecordingError(f"cannot send the recording to {url}: {exc}") from exc
    finally:
        rec.disconnect()


@contextlib.contextmanager
def _strict() -> Iterator[None]:
    """The SDK raises on a misuse instead of printing a warning and dropping the data."""
    before = rr.strict_mode()
    rr.set_strict_mode(True)
    try:
        yield
    finally:
        rr.set_strict_mode(before)


def blueprint(methods: Sequence[str]) -> rrb.Blueprint:
    """The viewer's layout for a recording of ``methods``."""
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial2DView(origin="map", name="energy map W(θ1, θ2) with the paths"),
                rrb.Spatial3DView(origin="world", name="arm"),
            ),
            rrb.Vertical(
                rrb.TimeSeriesView(
                    origin="paths",
                    contents=[f"paths/{m}/position/**" for m in methods]
                    + [f"paths/{m}/planned/**" for m in methods],
                    name="joint positions (rad)",
                ),
                rrb.TimeSeriesView(
                    origin="paths",
                    contents=[f"paths/{m}/current/**" for m in methods],
                    name="motor currents (A)",
                ),
                rrb.TimeSeriesView(
                    origin="paths",
                    contents=[f"paths/{m}/analyzer/power" for m in methods]
                    + [f"paths/{m}/predicted/power" for m in methods],
                    name="supply power (W)",
                ),
                rrb.TimeSeriesView(
                    origin="paths",
                    contents=[f"paths/{m}/analyzer/energy" for m in methods],
                    name="supply energy (J)",
                ),
                rrb.TextLogView(origin="events", name="protocol events"),
            ),
            column_shares=[2, 3],
        ),
        rrb.TimePanel(timeline="sim_time"),
        collapse_panels=True,
    )


@dataclass(frozen=True)
class _Clock:
    """Where one path's ticks lie on the recording's timelines."""

    rate_hz: float
    first_tick: int  # the path's earliest tick
    last_tick: int
    begin_ns: int  # sim_time of first_tick

    def ns(self, ticks: np.ndarray | Sequence[int]) -> np.ndarray:
        offset = np.asarray(ticks, dtype=np.int64) - self.first_tick
        return self.begin_ns + np.round(offset * (1e9 / self.rate_hz)).astype(np.int64)

    @property
    def end_ns(self) -> int:
        return int(self.ns([self.last_tick])[0])

    def indexes(self, ticks: np.ndarray | Sequence[int]) -> list[rr.TimeColumn]:
        ticks = np.asarray(ticks, dtype=np.int64)
        return [
            rr.TimeColumn("sim_time", duration=self.ns(ticks).astype("timedelta64[ns]")),
            rr.TimeColumn("tick", sequence=ticks),
        ]


def _planned_ticks(s: PathSamples) -> np.ndarray:
    return s.start_tick + np.round(np.asarray(s.planned_t) * s.rate_hz).astype(np.int64)


def _clocks(samples: Sequence[PathSamples]) -> list[_Clock]:
    """The paths one after the other on ``sim_time``, the first sample at 0."""
    clocks: list[_Clock] = []
    for s in samples:
        ticks = np.concatenate(
            [
                np.asarray(s.telemetry_tick, dtype=np.int64),
                np.asarray(s.reading_tick, dtype=np.int64),
                _planned_ticks(s),
                np.array([s.start_tick, s.end_tick, s.window_end_tick], dtype=np.int64),
                np.array([tick for tick, _, _ in _device_events(s)], dtype=np.int64),
            ]
        )
        first, last = int(ticks.min()), int(ticks.max())
        if not clocks:
            begin = 0
        else:
            prev = clocks[-1]
            if first > prev.last_tick and s.rate_hz == prev.rate_hz:  # the same controller's clock
                begin = int(prev.ns([first])[0])
            else:  # a fresh controller: its ticks start again
                begin = prev.end_ns + round(PATH_GAP_S * 1e9)
        clocks.append(_Clock(float(s.rate_hz), first, last, begin))
    return clocks


def _log_recording(rec: rr.RecordingStream, result: Comparison, recording_id: str, timeout_s: float) -> None:
    methods = [s.method for s in result.samples]
    rec.send_blueprint(blueprint(methods), make_active=False, make_default=True)
    (s1, s2), (g1, g2) = result.start_deg, result.goal_deg
    rec.send_recording_name(f"armsim ({s1:g}°, {s2:g}°) → ({g1:g}°, {g2:g}°): {', '.join(methods)}")
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    _log_map(rec, result)
    clocks = _clocks(result.samples)
    digests: list[str] = []
    streamed = {m.method: m for m in result.motions}
    for k, (s, clock) in enumerate(zip(result.samples, clocks, strict=True)):
        colour = _COLOURS[k % len(_COLOURS)]
        motion = streamed.get(s.method)
        _log_series(rec, s, clock, colour, result.robot, motion.trajectory if motion is not None else None)
        _log_arm(rec, result.robot, s, clock, colour)
        _log_events(rec, s, clock)
        block = sample_block(s)
        digests.append(_log_block(rec, f"paths/{s.method}/samples", block))
    by_method = {m.method: m for m in result.motions}
    motions = [by_method.get(m) for m in methods]
    predicted = {m.method: p.supply_j for m, p in zip(result.motions, result.predicted, strict=False)}
    run: Block = {
        "format": [FORMAT],
        "recording_id": [recording_id],
        "methods": methods,
        "moves": np.array(
            [np.nan if p is None or p.moves is None else p.moves for p in motions], dtype=np.float64
        ),
        "grid_cost": np.array(
            [np.nan if p is None or p.grid_cost is None else p.grid_cost for p in motions], dtype=np.float64
        ),
        "late": np.array([m in result.late for m in methods], dtype=np.bool_),
        "deadline_s": np.array([result.deadline_s], dtype=np.float64),
        "predicted_j": np.array([predicted.get(m, np.nan) for m in methods], dtype=np.float64),
    }
    settings = settings_block(result.settings)
    run_digest = _log_block(rec, "run", run, extra=prefixed(settings))
    rec.log("run/settings", rr.AnyValues(drop_untyped_nones=False, **arrow_of(settings)), static=True)
    # the marker comes last: everything before it is in the stream when it is written
    rec.flush(timeout_sec=timeout_s)
    marker: Block = {
        "format": [FORMAT],
        "paths": np.array([len(digests)], dtype=np.int64),
        "digest": [chain_digest(run_digest, digests)],
    }
    rec.log("run/complete", rr.AnyValues(**arrow_of(marker)), static=True)


def _log_map(rec: rr.RecordingStream, result: Comparison) -> None:
    grid = result.grid
    w = result.costs  # rows θ1 (as image y), columns θ2 (x)
    levels = np.round(w / w.max() * 65535).astype(np.uint16)  # W / max W in 16 bits: half a float image
    rec.log("map", rr.DepthImage(levels, colormap="viridis", meter=65535.0), static=True)
    t1, t2 = grid.theta1_deg(), grid.theta2_deg()

    def pixels(deg: np.ndarray) -> np.ndarray:
        return np.column_stack([(deg[:, 1] - t2[0]) / grid.step_deg, (deg[:, 0] - t1[0]) / grid.step_deg])

    by_method = {m.method: m for m in result.motions}
    for k, s in enumerate(result.samples):
        colour = _COLOURS[k % len(_COLOURS)]
        motion = by_method.get(s.method)
        if motion is not None:
            rec.log(
                f"map/paths/{s.method}",
                rr.LineStrips2D([pixels(motion.path_deg)], colors=[colour], radii=[0.6]),
                static=True,
            )
        if len(s.position):
            rec.log(
                f"map/executed/{s.method}",
                rr.LineStrips2D([pixels(np.degrees(s.position[:, 1:]))], colors=[colour], radii=[0.3]),
                static=True,
            )


def _shade(colour: tuple[int, int, int], joint: int) -> tuple[int, int, int]:
    """The method's colour, darker for θ0 and lighter for θ2, so a view of all joints tells them apart."""
    if joint == 0:
        return (colour[0] // 2, colour[1] // 2, colour[2] // 2)
    if joint == 2:
        return (
            (colour[0] + 255) // 2,
            (colour[1] + 255) // 2,
            (colour[2] + 255) // 2,
        )
    return colour


def _log_series(
    rec: rr.RecordingStream,
    s: PathSamples,
    clock: _Clock,
    colour: tuple[int, int, int],
    robot: Robot,
    trajectory: Trajectory | None,
) -> None:
    """The path's time series; ``trajectory`` (what was streamed) gives the energy model's predicted
    supply power beside the analyzer's."""
    from host.energy import electrical, gearbox_efficiency

    act = robot.actuator
    base, m = f"paths/{s.method}", s.method

    def series(
        path: str, name: str, ticks: np.ndarray, values: np.ndarray, tint: tuple[int, int, int], width: float
    ) -> None:
        rec.log(path, rr.SeriesLines(names=[name], colors=[tint], widths=[width]), static=True)
        if len(ticks):
            rec.send_columns(path, indexes=clock.indexes(ticks), columns=rr.Scalars.columns(scalars=values))

    telemetry = np.asarray(s.telemetry_tick, dtype=np.int64)
    planned = _planned_ticks(s)
    step = float(np.median(np.diff(planned))) if len(planned) > 1 else 1.0
    period = float(np.median(np.diff(telemetry))) if len(telemetry) > 1 else step
    plan = slice(None, None, max(1, round(period / max(step, 1.0))))  # at about the telemetry's rate
    planned = planned[plan]
    for j, joint in enumerate(JOINTS):
        tint = _shade(colour, j)
        series(f"{base}/position/{joint}", f"{m} {joint}", telemetry, s.position[:, j], tint, 2.0)
        series(f"{base}/planned/{joint}", f"{m} {joint} planned", planned, s.planned_q[plan, j], tint, 1.0)
        series(f"{base}/velocity/{joint}", f"{m} {joint} velocity", telemetry, s.velocity[:, j], tint, 2.0)
        series(f"{base}/current/{joint}", f"{m} {joint} current", telemetry, s.current[:, j], tint, 2.0)
        # the joint torque of the telemetered current, by the gearbox law (η driving, 1/η back-driven)
        current, speed = s.current[:, j], s.velocity[:, j]
        torque = (
            act.gear_ratio * act.torque_constant_nm_per_a * current * gearbox_efficiency(act, current, speed)
        )
        series(f"{base}/torque/{joint}", f"{m} {joint} torque", telemetry, torque, tint, 2.0)
    power = np.nan_to_num(np.asarray(s.supply_power, dtype=np.float64))
    series(f"{base}/supply_power", f"{m} supply power (telemetry)", telemetry, power, colour, 1.0)
    series(f"{base}/analyzer/power", f"{m} supply power", s.reading_tick, s.reading_power, colour, 2.0)
    series(f"{base}/analyzer/energy", f"{m} supply energy", s.reading_tick, s.reading_energy, colour, 2.0)
    if trajectory is not None and len(planned):
        # the model's supply power along the motion, then holding at its end until the window closes
        ticks = np.arange(s.start_tick, s.window_end_tick + 1, max(1, round(s.rate_hz / trajectory.rate_hz)))
        t = (ticks - s.start_tick) / s.rate_hz
        k = np.minimum(np.round(t * trajectory.rate_hz).astype(np.int64), len(trajectory.t) - 1)
        moving = t <= trajectory.duration_s
        q, qd, qdd = (
            trajectory.q[k],
            np.where(moving[:, None], trajectory.qd[k], 0.0),
            np.where(moving[:, None], trajectory.qdd[k], 0.0),
        )
        predicted = electrical(robot, q, qd, qdd).supply_w
        step = max(1, round(period / max(1.0, s.rate_hz / trajectory.rate_hz)))
        series(
            f"{base}/predicted/power",
            f"{m} supply power (model)",
            ticks[::step],
            predicted[::step],
            colour,
            1.0,
        )


def _log_arm(
    rec: rr.RecordingStream, robot: Any, s: PathSamples, clock: _Clock, colour: tuple[int, int, int]
) -> None:
    ticks = np.asarray(s.telemetry_tick, dtype=np.int64)
    if not len(ticks):
        return
    period = float(np.median(np.diff(ticks))) if len(ticks) > 1 else 1.0
    every = max(1, round(s.rate_hz / ARM_RATE_HZ / max(1.0, period)))
    q = np.asarray(s.position, dtype=np.float64)[::every]
    t0, t1, t2 = q[:, 0], q[:, 1], q[:, 2]
    reach1 = robot.l1 * np.cos(t1)
    reach2 = reach1 + robot.l2 * np.cos(t1 + t2)
    elbow = np.column_stack([reach1 * np.cos(t0), reach1 * np.sin(t0), robot.l1 * np.sin(t1)])
    tip = np.column_stack(
        [reach2 * np.cos(t0), reach2 * np.sin(t0), robot.l1 * np.sin(t1) + robot.l2 * np.sin(t1 + t2)]
    )
    points = np.stack([np.zeros_like(elbow), elbow, tip], axis=1)  # (n, 3 points, xyz)
    path = f"world/arm/{s.method}"
    rec.log(path, rr.LineStrips3D.from_fields(radii=[0.004], colors=[colour]), static=True)
    rec.log(path, rr.Points3D.from_fields(radii=[0.008], colors=[colour]), static=True)
    n = len(points)
    rec.send_columns(
        path,
        indexes=clock.indexes(ticks[::every]),
        columns=[
            *rr.LineStrips3D.columns(strips=list(points)),
            *rr.Points3D.columns(positions=points.reshape(-1, 3)).partition([3] * n),
        ],
    )


_DEVICE_EVENT = re.compile(r"^tick (\d+): (.*)$", re.S)


def _device_events(s: PathSamples) -> list[tuple[int, str, str]]:
    """The controller's own event log for the path, if the samples carry one (``device_events``: the
    lines of :attr:`protocol.session.DeviceEndpoint.events`, ``"tick N: text"``), as (tick, level,
    text); none otherwise."""
    events: list[tuple[int, str, str]] = []
    for line in getattr(s, "device_events", None) or ():
        match = _DEVICE_EVENT.match(str(line))
        if match is None:
            continue
        text = match.group(2)
        level = ERROR if text.startswith(("fault", "hello refused")) else INFO
        events.append((int(match.group(1)), level, f"controller: {text}"))
    return events


def _host_events(s: PathSamples) -> list[tuple[int, str, str]]:
    """What the host saw of the path, as (tick, level, text)."""
    info, warn = INFO, WARN
    events: list[tuple[int, str, str]] = []
    telemetry = np.asarray(s.telemetry_tick, dtype=np.int64)
    readings = np.asarray(s.reading_tick, dtype=np.int64)
    period = int(np.median(np.diff(telemetry))) if len(telemetry) > 1 else 0
    if len(telemetry):
        every = f", every {period} ticks" if period else ""
        events.append((int(telemetry[0]), info, f"first telemetry{every}"))
    if len(readings):
        events.append((int(readings[0]), info, "first power analyzer reading"))
    span = f"ticks {s.start_tick}…{s.end_tick}"
    events.append((s.start_tick, info, f"stream starts: {s.submitted} setpoints submitted for {span}"))
    lost = s.submitted - s.applied
    events.append(
        (
            s.end_tick,
            warn if lost or s.retransmissions else info,
            f"last setpoint due: {s.applied} of {s.submitted} applied"
            + (f", {lost} not applied" if lost else "")
            + f", {s.retransmissions} retransmitted; the arm holds at the goal",
        )
    )
    if period:
        gaps = np.flatnonzero(np.diff(telemetry) > 2 * period)
        for g in gaps[:20]:
            silent = int(telemetry[g + 1] - telemetry[g])
            events.append((int(telemetry[g]), warn, f"no telemetry for {silent} ticks"))
        if len(gaps) > 20:
            events.append((int(telemetry[gaps[20]]), warn, f"{len(gaps) - 20} more gaps in telemetry"))
    try:
        summary = summarize(s)
    except HostError as exc:
        events.append((s.window_end_tick, warn, f"energy window ends; no summary: {exc}"))
    else:
        events.append(
            (
                s.window_end_tick,
                info,
                f"energy window ends: {summary.energy_j:.4f} J supply energy, {summary.copper_loss_j:.4f} J "
                f"copper loss over {summary.window_s:g} s",
            )
        )
    return events


def _log_events(rec: rr.RecordingStream, s: PathSamples, clock: _Clock) -> None:
    events = sorted(_host_events(s) + _device_events(s), key=lambda e: e[0])
    rec.send_columns(
        f"events/{s.method}",
        indexes=clock.indexes([tick for tick, _, _ in events]),
        columns=rr.TextLog.columns(text=[text for _, _, text in events], level=[lvl for _, lvl, _ in events]),
    )


def _log_block(rec: rr.RecordingStream, entity: str, block: Block, *, extra: Block | None = None) -> str:
    """Log ``block`` at ``entity`` (static) with its digest (over ``extra`` too, which is logged
    elsewhere); returns the digest."""
    digest = block_digest({**block, **(extra or {})})
    rec.log(entity, rr.AnyValues(**arrow_of(block), digest=[digest]), static=True)
    return digest
