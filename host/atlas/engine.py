"""The atlas's work: one comparison per move on the in-process lockstep rig, batches of moves as the
tasks of a Dask distributed cluster.

:func:`run_batch` is the task. It runs in a worker process (or any process): it parses the robot
description it is sent once per process and keeps it, with its grid, in a cache keyed by the robot
file's digest and the grid step, so that a worker that runs many batches builds them once. Each move
is one :class:`host.experiment.Experiment` streamed to a :class:`host.devices.VirtualController`,
which starts a fresh rig at rest at every motion's start: a move's rows depend only on the move and
the settings, never on the batch it is in or the worker that ran it (lockstep runs are deterministic,
bit for bit; the tests hold it).

:func:`run_atlas` is the client: it starts the cluster (a local one on loopback by default,
:func:`host.atlas.cluster.local_cluster`, or connects to ``scheduler``), submits one task per batch
and hands each finished batch's rows to the store as it arrives. The client writes the store, not
the workers: the workers need no file system shared with it (a cluster's usually do not), there is
one writer so no two processes race on a file, and a task that the scheduler re-runs after losing a
worker still delivers its result to the client once, so every move is stored exactly once.
"""

from __future__ import annotations

import hashlib
import logging
import math
import subprocess
import tomllib
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from host.atlas.moves import Move
from host.devices import VirtualController
from host.errors import AtlasError, HostError, StreamError
from host.experiment import BASELINE, SLOWED, Comparison, Experiment, plan_comparison, plan_motion, saving_pct
from host.grid import Grid
from host.optimal import OPTIMAL
from host.powermap import power_map
from host.report import paths_json, report_of
from protocol.robot import Robot, parse_robot

__all__ = [
    "DEADLINES",
    "DEFAULT_BATCH",
    "DEFAULT_METHODS",
    "DEFAULT_WORKERS",
    "Job",
    "Settings",
    "batches",
    "code_version",
    "deadline_setting",
    "longest_first",
    "move_rows",
    "run_atlas",
    "run_batch",
    "warm",
]

log = logging.getLogger(__name__)

DEFAULT_METHODS = ("optimal", "paper", "equal-time", BASELINE)
DEFAULT_WORKERS = 2
# Moves per task. A move of the four default methods takes ~2.2 s of a worker; a task's overhead in
# the engine (scheduling, the round trip, the client's Parquet write) was measured at ~15–30 ms
# (bench/bench_atlas.py), so even one move per task stays under 5 %; four keeps the store's files few
# while a resume loses at most four moves of work per worker and the last tasks still balance.
DEFAULT_BATCH = 4


# Each move's deadline: "slowest" — the longest of the grid methods' durations (each path at the
# velocity limit), so that every method arrives and all are compared over one window; "linear" — the
# baseline's duration, as `armhost run` by default (slower paths are late and not compared); or a
# number of seconds for every move.
DEADLINES = ("slowest", BASELINE)


def deadline_setting(text: str) -> str:
    """``text`` as a deadline setting (:data:`DEADLINES` or a positive number of seconds)."""
    text = text.strip()
    if text in DEADLINES:
        return text
    try:
        value = float(text)
    except ValueError:
        raise AtlasError(f"--deadline: expected slowest, linear or seconds, got {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise AtlasError(f"--deadline: must be a positive number of seconds, got {text!r}")
    return text


@dataclass(frozen=True)
class Settings:
    """What a move's rows depend on, beside the move and the robot: the same settings, the same rows."""

    methods: tuple[str, ...]
    step: str | None  # the planning grid's step, degrees (None: the robot file's)
    acceleration_limit: float
    stream_rate: int
    deadline: str  # "slowest", "linear" or seconds (see DEADLINES)
    transport: str

    def to_json(self) -> dict[str, Any]:
        doc = asdict(self)
        doc["methods"] = list(self.methods)
        return doc


@dataclass(frozen=True)
class Job:
    """Everything a worker needs besides the moves: the robot description's text (so that a worker
    needs no file of the client's) and its digest, the settings and the client's code version."""

    robot_toml: str
    robot_digest: str
    settings: Settings
    code_version: str

    @classmethod
    def of(cls, robot_toml: str, settings: Settings, version: str) -> Job:
        digest = "sha256:" + hashlib.sha256(robot_toml.encode("utf-8")).hexdigest()
        return cls(robot_toml, digest, settings, version)


def code_version() -> str:
    """The package's version, and ``git describe`` of the source tree when it is one (``+g…``)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        text = version("armsim")
    except PackageNotFoundError:
        text = "unknown"
    tree = Path(__file__).resolve().parent.parent.parent
    if (tree / ".git").exists():
        try:
            out = subprocess.run(
                ["git", "-C", str(tree), "describe", "--always", "--dirty", "--tags"],
                capture_output=True,
                text=True,
                timeout=10,
                check=False,
            )
        except (OSError, subprocess.SubprocessError):
            return text
        if out.returncode == 0 and out.stdout.strip():
            text += "+g" + out.stdout.strip()
    return text


# --- the worker's side -------------------------------------------------------------------------------


@dataclass(frozen=True)
class Rig:
    """What a worker builds once per robot and grid: the robot, its grid and power map, and the
    controller (which starts a fresh simulated device for every motion)."""

    robot: Robot
    grid: Grid
    costs: np.ndarray
    controller: VirtualController


_CACHE: dict[tuple[str, str | None, str], Rig] = {}


def rig_of(job: Job) -> Rig:
    """The :class:`Rig` of ``job``, built once per process."""
    key = (job.robot_digest, job.settings.step, job.settings.transport)
    if key not in _CACHE:
        robot = parse_robot(tomllib.loads(job.robot_toml))
        grid = Grid.for_robot(robot, job.settings.step)
        _CACHE[key] = Rig(
            robot, grid, power_map(robot, grid), VirtualController(robot, job.settings.transport)
        )
    return _CACHE[key]


def warm(job: Job) -> None:
    """Build ``job``'s rig in this process (:func:`rig_of`), returning nothing to send back."""
    rig_of(job)


def run_batch(job: Job, moves: list[Move]) -> list[dict[str, Any]]:
    """The rows of ``moves`` (one per move × method, in move order): the task of the engine."""
    rig = rig_of(job)
    rows: list[dict[str, Any]] = []
    for move in moves:
        rows.extend(move_rows(job, rig, move))
    return rows


def _deadline(job: Job, rig: Rig, start: tuple[int, int], goal: tuple[int, int]) -> float | None:
    """The move's deadline under the settings (``None``: the baseline's duration)."""
    setting = job.settings.deadline
    if setting == BASELINE:
        return None
    if setting != "slowest":
        return float(setting)
    durations = []
    for method in job.settings.methods:
        if method == OPTIMAL:
            continue
        try:
            motion = plan_motion(
                rig.robot,
                rig.grid,
                rig.costs,
                start,
                goal,
                method,
                acceleration_limit=job.settings.acceleration_limit,
            )
        except HostError:  # the comparison will say why this one cannot
            continue
        durations.append(motion.trajectory.duration_s)
    return max(durations) if durations else None


def _base(job: Job, move: Move, method: str) -> dict[str, Any]:
    (s1, s2), (g1, g2) = move.start_deg, move.goal_deg
    return {
        "move_id": move.id,
        "start_theta1_deg": s1,
        "start_theta2_deg": s2,
        "goal_theta1_deg": g1,
        "goal_theta2_deg": g2,
        "move_length_deg": move.length_deg,
        "method": method,
        "code_version": job.code_version,
        "robot_digest": job.robot_digest,
    }


def _refused(job: Job, move: Move, method: str, status: str, reason: str) -> dict[str, Any]:
    return {
        **_base(job, move, method),
        "status": status,
        "infeasible": status == "infeasible",
        "reason": reason,
    }


def move_rows(job: Job, rig: Rig, move: Move) -> list[dict[str, Any]]:
    """One row per method of ``move``, and one for the straight line slowed to the deadline
    (``linear-slowed``) where the deadline is later than the straight line's: what the analyzer
    measured and the energy model predicted (the fields of :func:`host.report.paths_json`), the
    savings against ``linear``, against ``linear-slowed`` and against the cheaper of the two, and
    why a method has no figures (``infeasible``: it cannot be planned or the actuators cannot produce
    it, with the reason; ``failed``: its stream failed)."""
    settings = job.settings
    robot, grid = rig.robot, rig.grid
    methods = list(settings.methods)
    refused: dict[str, dict[str, Any]] = {}
    start, goal = grid.index_of(move.start, "start"), grid.index_of(move.goal, "goal")
    deadline = _deadline(job, rig, start, goal)
    experiment = None
    while methods:
        try:
            experiment = Experiment(
                plan_comparison(
                    robot,
                    grid,
                    start,
                    goal,
                    methods,
                    acceleration_limit=settings.acceleration_limit,
                    stream_rate=settings.stream_rate,
                    deadline_s=deadline,
                )
            )
            break
        except HostError as exc:
            head = exc.method
            if head is not None and head in methods and head != BASELINE:  # that method alone cannot
                methods.remove(head)
                refused[head] = _refused(job, move, head, "infeasible", exc.unqualified)
                continue
            alone = {m: _why(job, rig, start, goal, m, deadline) for m in methods}
            if alone.get(BASELINE) is not None or all(alone.values()) or not any(alone.values()):
                # the move itself, or the baseline every method is timed against
                for m in methods:
                    refused[m] = _refused(job, move, m, "infeasible", str(exc))
                methods = []
            for m, why in alone.items():
                if why is not None and m in methods:
                    methods.remove(m)
                    refused[m] = _refused(job, move, m, "infeasible", why)
    measured: dict[str, dict[str, Any]] = {}
    if experiment is not None:
        try:
            comparison = experiment.run(rig.controller)
        except StreamError as exc:
            comparison = experiment.result()
            for m in methods[len(comparison.motions) :]:
                refused[m] = _refused(job, move, m, "failed", str(exc))
        measured = _measured(job, move, comparison)
    rows = [measured[m] if m in measured else refused[m] for m in settings.methods]
    if SLOWED in measured:  # the straight line slowed to the deadline, where the comparison had it
        rows.append(measured[SLOWED])
    return rows


def _why(
    job: Job, rig: Rig, start: tuple[int, int], goal: tuple[int, int], method: str, deadline: float | None
) -> str | None:
    """Why ``method`` alone (with the baseline it is timed against) cannot do the move, or ``None``."""
    s = job.settings
    try:
        plan_comparison(
            rig.robot,
            rig.grid,
            start,
            goal,
            [method],
            acceleration_limit=s.acceleration_limit,
            stream_rate=s.stream_rate,
            deadline_s=deadline,
        )
    except HostError as exc:
        return str(exc)
    return None


def _measured(job: Job, move: Move, comparison: Comparison) -> dict[str, dict[str, Any]]:
    rows = {}
    summaries, late = comparison.summaries, comparison.late
    line = comparison.baseline  # the cheaper straight line measured
    for k, path in enumerate(paths_json(report_of(comparison))):
        method = str(path["method"])
        first = [summaries[k], *summaries[:k], *summaries[k + 1 :]]
        rows[method] = {
            **_base(job, move, method),
            **path,
            "deadline_s": comparison.deadline_s,
            "late": not path["arrives_by_deadline"],
            "status": "ok",
            "infeasible": False,
            "reason": None,
            "saving_pct": saving_pct(first, late),
            "copper_saving_pct": saving_pct(first, late, copper=True),
            "slowed_saving_pct": saving_pct(first, late, baseline=SLOWED),
            "slowed_copper_saving_pct": saving_pct(first, late, copper=True, baseline=SLOWED),
            "line_saving_pct": saving_pct(first, late, baseline=line),
        }
    return rows


# --- the client's side -------------------------------------------------------------------------------


def batches(moves: list[Move], size: int) -> list[list[Move]]:
    """``moves`` in consecutive batches of ``size`` (the last may be shorter)."""
    if size < 1:
        raise AtlasError(f"--batch: must be at least 1, got {size}")
    return [moves[k : k + size] for k in range(0, len(moves), size)]


def longest_first(work: list[list[Move]]) -> list[list[Move]]:
    """The batches in the order to run them: the longest first, by the joints' travel
    (:attr:`~host.atlas.moves.Move.span_deg`, which a move's simulated time grows with: correlation
    0.88 over the 200-move atlas), ties in move order. Run in the order they come, a long batch
    dealt last keeps one worker busy while the others idle (24 moves on 2 workers: 1.75x); longest
    first, what is left at the end is the shortest (the LPT rule)."""
    return sorted(work, key=lambda batch: -sum(m.span_deg for m in batch))


Progress = Callable[[int, int], None]  # (moves done, moves to do)


def run_atlas(
    job: Job,
    work: list[list[Move]],
    store: Callable[[list[dict[str, Any]]], object],
    *,
    scheduler: str | None = None,
    workers: int = DEFAULT_WORKERS,
    dashboard: bool = False,
    progress: Progress | None = None,
    started: Callable[[str], None] | None = None,
) -> None:
    """Run every batch of ``work`` on the cluster, the longest first (:func:`longest_first`), and
    call ``store`` with each batch's rows as it finishes (in the order they finish). ``scheduler``:
    the address of a running scheduler (else a local cluster of ``workers`` processes on 127.0.0.1,
    its dashboard and any HTTP port only if ``dashboard``); ``started`` is told the scheduler's
    address and, with ``dashboard``, where the dashboard is. The warnings Dask raises here (a taken
    dashboard port, …) are log lines (:func:`host.atlas.cluster.dask_warnings_logged`)."""
    from distributed import Client, as_completed

    from host.atlas.cluster import dask_warnings_logged, local_cluster

    if not 1 <= workers <= 1024:
        raise AtlasError(f"--workers: must be 1..1024, got {workers}")
    with dask_warnings_logged():
        total = sum(len(b) for b in work)
        cluster = None
        client = None
        try:
            if scheduler is None:
                cluster = local_cluster(workers, dashboard)
                client = Client(cluster)  # type: ignore[no-untyped-call]
            else:
                try:
                    client = Client(scheduler, timeout=30)  # type: ignore[no-untyped-call]
                except (OSError, TimeoutError, ValueError) as exc:
                    raise AtlasError(f"--scheduler: cannot reach {scheduler}: {exc}") from None
            client.run(warm, job)  # every worker builds its rig now, not inside its first task
            if started is not None:
                where = str(client.scheduler_info().get("address", scheduler))
                if dashboard and cluster is not None:
                    where += f", dashboard {client.dashboard_link}"
                started(where)
            order = longest_first(work)  # the scheduler runs the higher priority first
            futures = {
                client.submit(run_batch, job, batch, pure=False, priority=len(order) - k): batch
                for k, batch in enumerate(order)
            }
            done = 0
            if progress is not None:
                progress(done, total)
            for future in as_completed(futures):  # type: ignore[no-untyped-call]
                batch = futures.pop(future)
                try:
                    rows = future.result()
                except Exception as exc:
                    raise AtlasError(
                        f"the batch of moves {batch[0].id}–{batch[-1].id} failed: {type(exc).__name__}: {exc}"
                    ) from exc
                store(rows)
                done += len(batch)
                if progress is not None:
                    progress(done, total)
        finally:
            if client is not None:
                client.close()  # type: ignore[no-untyped-call]
            if cluster is not None:
                cluster.close()


def eta(done: int, total: int, elapsed_s: float) -> float:
    """Seconds left at the rate so far (``inf`` before anything is done)."""
    return math.inf if done <= 0 else elapsed_s / done * (total - done)
