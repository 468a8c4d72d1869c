"""Rerun recordings of a run (rerun-sdk 0.41), and reading them back.

Layout of a recording (timeline ``sim_time``, device time since the first path's start):

- ``map`` — the energy map W(θ1, θ2) as a colour-mapped image, with every path drawn over it
  (``map/paths/<method>``: the grid path, ``map/executed/<method>``: the telemetered one);
- ``paths/<method>/…`` — time series: ``position/θk``, ``planned/θk``, ``velocity/θk``,
  ``current/θk``, ``torque/θk`` (from current through the actuator's torque constant),
  ``supply_power``, ``analyzer/power``, ``analyzer/energy``; and ``paths/<method>/samples``, the
  raw arrays :func:`host.streaming.summarize` needs, as static values, so that
  ``armhost replay`` recomputes exactly what ``armhost run`` printed;
- ``arm/<method>`` — the arm in 3D (base, elbow, end effector) at 50 Hz;
- ``events`` — what happened on the link, as a text log.

Bulk series go through ``send_columns``; the blueprint that lays them out is embedded in the file.
"""

from __future__ import annotations

import contextlib
import math
import os
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from host.errors import RecordingError
from host.streaming import HOLD_S, PathSamples, summarize

if TYPE_CHECKING:
    from host.experiment import Comparison
    from host.report import Report

__all__ = ["RecordingError", "read_report", "read_samples", "record"]

JOINTS = ("θ0", "θ1", "θ2")
_ARRAYS = (
    "planned_t",
    "planned_q",
    "telemetry_tick",
    "position",
    "velocity",
    "current",
    "supply_power",
    "reading_tick",
    "reading_power",
    "reading_energy",
)
_SCALARS = (
    "rate_hz",
    "start_tick",
    "end_tick",
    "window_end_tick",
    "resistance_ohm",
    "submitted",
    "applied",
    "retransmissions",
)


def _time(ticks: np.ndarray, rate: float, offset: int) -> rr.TimeColumn:
    ns = np.round((np.asarray(ticks, dtype=np.int64) - offset) * (1e9 / rate)).astype(np.int64)
    return rr.TimeColumn("sim_time", duration=ns.astype("timedelta64[ns]"))


def _series(
    rec: rr.RecordingStream, path: str, ticks: np.ndarray, values: np.ndarray, rate: float, offset: int
) -> None:
    if len(ticks):
        rec.send_columns(
            path, indexes=[_time(ticks, rate, offset)], columns=rr.Scalars.columns(scalars=values)
        )


def blueprint(methods: list[str]) -> rrb.Blueprint:
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial2DView(origin="map", name="energy map W(θ1, θ2) with the paths"),
                rrb.Spatial3DView(origin="arm", name="arm"),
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
                    contents=[f"paths/{m}/analyzer/power" for m in methods],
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
        collapse_panels=True,
    )


def record(path: str | Path, result: Comparison) -> None:
    """Write ``result`` to ``path`` as a Rerun recording with its blueprint embedded; raises
    :class:`RecordingError` if the file cannot be written.

    The recording is written to a temporary file beside ``path`` and renamed to it only when it is
    complete: whatever stops the writing (an error, Ctrl-C, a full disk), no partial file is left at
    ``path``, and an existing file there is replaced only by a complete one.
    """
    target = Path(path)
    methods = [s.method for s in result.samples]
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".partial", dir=target.parent)
    except OSError as exc:
        raise RecordingError(f"cannot write {path}: {exc.strerror or exc}") from exc
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # as open() would create it (mkstemp makes it 0600)
    try:
        rec = rr.RecordingStream("armsim", recording_id=f"armsim-run-{'-'.join(methods)}")
        try:
            try:  # rerun's file sink reports I/O failures as RuntimeError
                rec.save(tmp, default_blueprint=blueprint(methods))
            except (RuntimeError, OSError) as exc:
                raise RecordingError(f"cannot write {path}: {exc}") from exc
            _log_run(rec, result, methods)
            try:
                rec.flush()
            except (RuntimeError, OSError) as exc:
                raise RecordingError(f"cannot write {path}: {exc}") from exc
        finally:
            rec.disconnect()
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def _log_run(rec: rr.RecordingStream, result: Comparison, methods: list[str]) -> None:
    robot, grid = result.robot, result.grid
    # the map: rows θ1 (as image y), columns θ2 (x)
    w = result.costs
    rec.log(
        "map", rr.DepthImage((w / w.max()).astype(np.float32), colormap="viridis", meter=1.0), static=True
    )
    t1, t2 = grid.theta1_deg(), grid.theta2_deg()

    def pixels(deg: np.ndarray) -> np.ndarray:
        return np.column_stack([(deg[:, 1] - t2[0]) / grid.step_deg, (deg[:, 0] - t1[0]) / grid.step_deg])

    colours = [(255, 80, 80), (80, 200, 255), (255, 220, 60), (160, 255, 120)]
    for k, (p, s) in enumerate(zip(result.motions, result.samples, strict=True)):
        colour = colours[k % len(colours)]
        rec.log(
            f"map/paths/{s.method}",
            rr.LineStrips2D([pixels(p.path_deg)], colors=[colour], radii=[0.6]),
            static=True,
        )
        executed = np.degrees(s.position[:, 1:])
        rec.log(
            f"map/executed/{s.method}",
            rr.LineStrips2D([pixels(executed)], colors=[colour], radii=[0.3]),
            static=True,
        )
    offset = result.samples[0].start_tick if result.samples else 0
    elapsed = 0
    act = robot.actuator
    k_torque = act.gear_ratio * act.efficiency * act.torque_constant_nm_per_a
    for s in result.samples:
        base = f"paths/{s.method}"
        shift = offset - (s.start_tick - elapsed)  # paths follow each other on the timeline
        rate = s.rate_hz
        for j, name in enumerate(JOINTS):
            _series(rec, f"{base}/position/{name}", s.telemetry_tick, s.position[:, j], rate, shift)
            _series(rec, f"{base}/velocity/{name}", s.telemetry_tick, s.velocity[:, j], rate, shift)
            _series(rec, f"{base}/current/{name}", s.telemetry_tick, s.current[:, j], rate, shift)
            _series(rec, f"{base}/torque/{name}", s.telemetry_tick, s.current[:, j] * k_torque, rate, shift)
            planned_ticks = s.start_tick + np.round(s.planned_t * rate).astype(np.int64)
            _series(rec, f"{base}/planned/{name}", planned_ticks, s.planned_q[:, j], rate, shift)
        _series(rec, f"{base}/supply_power", s.telemetry_tick, np.nan_to_num(s.supply_power), rate, shift)
        _series(rec, f"{base}/analyzer/power", s.reading_tick, s.reading_power, rate, shift)
        _series(rec, f"{base}/analyzer/energy", s.reading_tick, s.reading_energy, rate, shift)
        _arm(rec, robot, s, shift)
        rec.set_time("sim_time", duration=np.timedelta64(int((s.start_tick - shift) * 1e9 / rate), "ns"))
        rec.log(
            "events",
            rr.TextLog(
                f"{s.method}: streaming {s.submitted} setpoints, applied {s.applied}, "
                f"{s.retransmissions} retransmitted",
                level=rr.TextLogLevel.INFO,
            ),
        )
        rec.set_time("sim_time", duration=np.timedelta64(int((s.window_end_tick - shift) * 1e9 / rate), "ns"))
        rec.log("events", rr.TextLog(f"{s.method}: stopped, holding", level=rr.TextLogLevel.INFO))
        rec.log(f"{base}/samples", rr.AnyValues(**_encode(s)), static=True)
        # the next path starts one holding window after this one's window ends
        elapsed = s.window_end_tick - s.start_tick + elapsed + round(HOLD_S * rate)
    rec.log(
        "run",
        rr.AnyValues(
            methods=methods,
            moves=np.array(
                [np.nan if p.moves is None else p.moves for p in result.motions], dtype=np.float64
            ),
            grid_cost=np.array(
                [np.nan if p.grid_cost is None else p.grid_cost for p in result.motions], dtype=np.float64
            ),
            deadline_s=np.array([result.deadline_s], dtype=np.float64),
            late=result.late or [""],
            settings=[f"{k}={v}" for k, v in sorted(result.settings.items())],
        ),
        static=True,
    )


def _arm(rec: rr.RecordingStream, robot: Any, s: PathSamples, shift: int) -> None:
    every = max(
        1,
        round(
            s.rate_hz / 50 / max(1, np.median(np.diff(s.telemetry_tick)) if len(s.telemetry_tick) > 1 else 1)
        ),
    )
    for k in range(0, len(s.telemetry_tick), every):
        t0, t1, t2 = s.position[k]
        reach1 = robot.l1 * math.cos(t1)
        reach2 = reach1 + robot.l2 * math.cos(t1 + t2)
        points = [
            (0.0, 0.0, 0.0),
            (reach1 * math.cos(t0), reach1 * math.sin(t0), robot.l1 * math.sin(t1)),
            (
                reach2 * math.cos(t0),
                reach2 * math.sin(t0),
                robot.l1 * math.sin(t1) + robot.l2 * math.sin(t1 + t2),
            ),
        ]
        rec.set_time(
            "sim_time", duration=np.timedelta64(int((s.telemetry_tick[k] - shift) * 1e9 / s.rate_hz), "ns")
        )
        rec.log(
            f"arm/{s.method}", rr.LineStrips3D([points], radii=[0.004]), rr.Points3D(points, radii=[0.008])
        )


def _encode(s: PathSamples) -> dict[str, Any]:
    values: dict[str, Any] = {"method": s.method}
    for name in _SCALARS:
        values[name] = float(getattr(s, name))
    for name in _ARRAYS:
        array = np.asarray(getattr(s, name))
        values[name] = array.astype(np.float64).ravel()
        values[f"{name}__shape"] = np.asarray(array.shape, dtype=np.float64)
    return values


def read_samples(path: str | Path) -> tuple[list[PathSamples], dict[str, Any]]:
    """The per-path samples stored in a recording written by :func:`record`, in run order, and the
    run's own values (methods, moves, grid costs, settings)."""
    try:
        reader = rr.chunk.RrdReader(str(path))
        chunks = list(reader.stream())
    except Exception as exc:  # the reader raises several kinds on a bad file
        raise RecordingError(f"cannot read {path}: {exc}") from exc
    found: dict[str, PathSamples] = {}
    run: dict[str, Any] = {}
    for chunk in chunks:
        entity = str(chunk.entity_path)
        if entity == "/run":
            batch = chunk.to_record_batch()
            run = {
                name: batch.column(name).to_pylist()[0]
                for name in batch.schema.names
                if not name.startswith("rerun.")
            }
        if not (entity.startswith("/paths/") and entity.endswith("/samples")):
            continue
        batch = chunk.to_record_batch()
        columns = {
            name: batch.column(name).to_pylist()[0]
            for name in batch.schema.names
            if ":" not in name and not name.startswith("rerun.")
        }
        method = str(columns["method"][0])
        kwargs: dict[str, Any] = {"method": method}
        for name in _SCALARS:
            value = float(columns[name][0])
            kwargs[name] = value if name in ("rate_hz", "resistance_ohm") else int(value)
        for name in _ARRAYS:
            shape = tuple(int(v) for v in columns[f"{name}__shape"])
            array = np.asarray(columns[name], dtype=np.float64).reshape(shape)
            kwargs[name] = array.astype(np.int64) if name.endswith("_tick") else array
        found[method] = PathSamples(**kwargs)
    if not found or not run:
        raise RecordingError(f"{path} holds no armsim run (no paths/*/samples)")
    order = [str(m) for m in run["methods"]]
    pairs = (str(item).split("=", 1) for item in run.get("settings", []))
    run["settings"] = {key: _setting_value(value) for key, value in pairs}
    return [found[m] for m in order if m in found], run


def _setting_value(text: str) -> bool | int | float | str:
    """A recorded setting as ``run`` had it: a bool, an int or a float if it reads as one, else the
    text."""
    if text in ("True", "False"):
        return text == "True"
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def read_report(path: str | Path) -> tuple[Report, dict[str, Any]]:
    """The report of the run recorded in ``path`` (recomputed from its samples, as ``run`` computed
    it) and the run's settings."""
    from host.report import Report

    samples, run = read_samples(path)
    methods = [s.method for s in samples]
    index = {str(m): k for k, m in enumerate(run["methods"])}

    def value(name: str, method: str) -> float | None:
        v = float(run[name][index[method]])
        return None if math.isnan(v) else v

    moves = [value("moves", m) for m in methods]
    return (
        Report(
            [summarize(s) for s in samples],
            [None if m is None else int(m) for m in moves],
            [value("grid_cost", m) for m in methods],
            float(run["deadline_s"][0]),
            [str(m) for m in run.get("late", []) if m],
        ),
        run["settings"],
    )
