"""The energy-optimal motion between two poses: the grid planners' paths as candidates, each timed
for the least supply energy, the best refined in path and timing together.

The grid methods (:mod:`host.planning`) minimise ΣW, a proxy for copper loss at rest; what the
supply pays also depends on the timing, the back-EMF work, the gearbox and the board's draw, over
a window shared by every motion compared (the deadline plus the hold, in whole analyzer updates:
:func:`host.window.window_for`). So :func:`optimal_motion`:

1. plans the candidates: ``exact``, ``paper``, ``equal-time`` and ``linear``, each also planned
   from the goal back to the start (its reverse can differ where costs tie), and each reflected
   about the straight joint line from start to goal where that stays inside the joint limits;
   duplicates are dropped;
2. times each one optimally (:func:`host.timing.optimal_timing`) along its FIR-smoothed trace, first
   coarsely to rank them, then the best and the straight line finely;
3. refines the best: its grid path smoothed more widely (the FIR filters of
   :func:`host.trajectory.from_path` built for lower accelerations, which lower and broaden the
   rounded corners), each timed optimally, then bent by a pattern search (:mod:`host.shaping`);
   each refined shape is kept only if it predicts less energy;
4. refines the motion so found in path and timing together, as one problem on the joint
   trajectory warm-started from it (:mod:`host.refine`: the grid's paths stop where their graph
   does, and a timing along a fixed path cannot move it), kept only if the exact model prices it
   lower and its samples keep every limit; and from a second start no grid path gives, the joints
   in sequence (:func:`host.shaping.sequenced`: the one that travels further moving throughout,
   the other in the second half), refined on a coarse spline, kept where it spends less still;
5. never returns a motion the model predicts to cost more than the optimally timed straight line,
   nor than the straight line slowed uniformly to the deadline (:mod:`host.baselines`).
"""

from __future__ import annotations

import dataclasses
import math
import re
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import NoReturn

import numpy as np

from host.baselines import LINEAR, SLOWED, honest_baseline, slowed_line
from host.energy import WindowEnergy, checked_from_path, hold_power, window_energy
from host.errors import MotionInfeasibleError, PlanningError, TrajectoryError
from host.grid import Grid
from host.planning import METHODS, plan
from host.refine import refined_motion
from host.shaping import bend, inside, sequenced, wider_rounding
from host.timing import SmoothPath, TimeScaling, optimal_timing
from host.trajectory import Trajectory, from_path
from host.window import window_for
from protocol.robot import Robot

__all__ = ["MOTION_METHODS", "OPTIMAL", "Candidate", "OptimalMotion", "optimal_motion", "time_optimally"]

GRID_METHODS = tuple(METHODS)  # the candidates' planners
OPTIMAL = "optimal"  # the method name of this module's motion
MOTION_METHODS = (OPTIMAL, *GRID_METHODS)  # what a comparison or a plan may ask for; the default first
SCREEN_STATIONS = 24  # speed-profile intervals when ranking candidates (energies within ~0.1%)
FINAL_STATIONS = 60
AS_PLANNED = "as planned"  # in ``chosen``: the candidate timed as its planner times it
ROUNDED_FOR = "rounded for "  # in ``chosen``: the refinement's rounding, e.g. "rounded for 11 rad/s²"
HOLD = "hold"  # ``chosen`` where start and goal are the same pose: no motion, the arm holds it
PLANNED_SPREAD = 0.03  # candidates costing more than this above the cheapest, as planned, are not timed
ROUNDING = 0.75  # candidates are rounded by from_path for this fraction of the acceleration limit
ROUNDINGS = (1.0, 0.55)  # the refinement's other roundings
BENT = "bent"  # in ``chosen``: the path bent by a pattern search (:func:`host.shaping.bend`)
BEND_STEPS_DEG = (24.0, 8.0, 3.0)  # the pattern search's steps of each offset's amplitude
BEND_BUDGET = 28  # coarse timings the bending may spend (the joint refinement polishes after it)
JOINTLY = "; refined jointly"  # in ``chosen``: path and timing then refined together (host.refine)
SEQUENCED = "the joints in sequence"  # in ``chosen``: the joint refinement's second start won
# the second start's refinement (host.shaping.sequenced): a screen on a coarse spline, this many
# intervals and Newton steps a stage (bench move #10: 0.2197 J in the model, against 0.2322 from
# the grid's motion; 16 intervals or 20 steps stop in the grid's basin, 0.2316 J; measured)
_SEQUENCED_TEXT = (
    "the joints in sequence (the one that travels further moving throughout, the other waiting half "
    "the motion and then moving), a start no grid path gives"
)
SEQUENCE_SEGMENTS = 20
SEQUENCE_STEPS = 25


@dataclass(frozen=True, slots=True, eq=False)
class Candidate:
    """One candidate path and its predicted supply energies (J) over the shared window.

    ``name``: the grid method, with ``reversed`` (planned from the goal) or ``reflected`` (about
    the straight line), or the refinement's rounding; ``path_deg`` its grid path (``None`` for a
    reflection); ``project_*``: as ``armhost run`` times it (:func:`host.trajectory.from_path`),
    ``None`` if that timing misses the deadline or breaks a limit; ``optimal_*``: timed optimally
    on the coarse profile that ranks the candidates, ``None`` (and ``note`` says why) if no timing
    meets the deadline; ``fine_energy_j``: timed on the fine profile, for those that were (the
    chosen one, the straight line)."""

    name: str
    path_deg: np.ndarray | None
    project_energy_j: float | None
    project_duration_s: float | None
    optimal_energy_j: float | None = None
    optimal_duration_s: float | None = None
    fine_energy_j: float | None = None
    note: str = ""

    def to_json(self) -> dict[str, object]:
        return {
            "name": self.name,
            "project_energy_j": self.project_energy_j,
            "project_duration_s": self.project_duration_s,
            "optimal_energy_j": self.optimal_energy_j,
            "optimal_duration_s": self.optimal_duration_s,
            "fine_energy_j": self.fine_energy_j,
            "note": self.note,
        }


@dataclass(frozen=True, slots=True, eq=False)
class OptimalMotion:
    """The energy-optimal motion and how it was found.

    ``trajectory``: θ1, θ2 at 1000 Hz, rest to rest, limits checked on its samples; ``chosen``:
    the candidate it came from (``"…, rounded for 11 rad/s²"`` after the refinement, ``"hold"``
    where start and goal are the same pose; :attr:`chosen_text` in words); ``energy``: its
    predicted energies over ``window_s``; ``deadline_s``: it arrives by then; ``baseline_j``: the
    straight line as ``armhost run`` times it and ``linear_optimal_j`` timed optimally, both over
    the same window; ``slowed_j`` the straight line slowed uniformly to the deadline
    (:func:`host.baselines.slowed_line`; ``None`` where the deadline is the straight line's);
    ``candidates``: every candidate's figures; ``timings_ms``: planning steps (``plan`` the grid
    searches, ``screen`` the coarse timings, ``timing`` the fine ones, ``refine`` the joint
    refinement, ``total``); ``newton_steps``: of every timing solved."""

    trajectory: Trajectory
    chosen: str
    energy: WindowEnergy
    window_s: float
    deadline_s: float
    baseline_j: float
    linear_optimal_j: float
    candidates: tuple[Candidate, ...]
    timings_ms: dict[str, float] = field(default_factory=dict)
    newton_steps: int = 0
    slowed_j: float | None = None

    @property
    def chosen_text(self) -> str:
        """:attr:`chosen` in words: the candidate path (and those that found the same), how it was
        shaped, and how it is timed."""
        if self.holds_still:
            return "none: start and goal are the same pose"
        if self.chosen.endswith(JOINTLY):
            unrefined = self.chosen.removesuffix(JOINTLY)
            return (
                _SEQUENCED_TEXT
                if unrefined == SEQUENCED
                else dataclasses.replace(self, chosen=unrefined).chosen_text
            ) + "; then path and timing refined together as one problem, from that motion"
        names, _, shaped = self.chosen.partition(", ")
        if shaped == BENT or shaped.endswith(" and " + BENT):
            unbent = names + ("" if shaped == BENT else ", " + shaped.removesuffix(" and " + BENT))
            return (
                dataclasses.replace(self, chosen=unbent).chosen_text
                + "; the path then bent where the timing finds it pays (path and timing refined together)"
            )
        first, *same = names.split(" = ")
        finds = "finds" if len(same) == 1 else "find"
        text = f"the {first} path" + (f" ({', '.join(same)} {finds} the same)" if same else "")
        if shaped == AS_PLANNED:
            return f"{text}, timed as planned (no timing of a candidate spends less)"
        if shaped.startswith(ROUNDED_FOR):  # the limit stays; only the corners' smoothing is gentler
            return (
                f"{text}, its corners rounded wider, as the smoothing for {shaped[len(ROUNDED_FOR) :]} "
                "rounds them (the model finds that spends less), timed for the least supply energy "
                f"within the {self.trajectory.acceleration_limit:g} rad/s² limit"
            )
        return text + (f", {shaped}" if shaped else "") + ", timed for the least supply energy"

    @property
    def holds_still(self) -> bool:
        """Whether there is no motion: start and goal are the same pose, which the arm holds."""
        return self.chosen == HOLD

    @property
    def saving_pct(self) -> float:
        """Predicted saving against the straight line as ``armhost run`` times it (%)."""
        return 100.0 * (1.0 - self.energy.supply_j / self.baseline_j)

    @property
    def baseline(self) -> str:
        """The cheaper straight line as predicted (:func:`host.baselines.honest_baseline`)."""
        return honest_baseline({LINEAR: self.baseline_j, SLOWED: self.slowed_j})

    @property
    def honest_saving_pct(self) -> float:
        """Predicted saving against :attr:`baseline` (%)."""
        against = self.slowed_j if self.baseline == SLOWED and self.slowed_j is not None else self.baseline_j
        return 100.0 * (1.0 - self.energy.supply_j / against)

    def to_json(self) -> dict[str, object]:
        return {
            "chosen": self.chosen,
            "energy_j": self.energy.supply_j,
            "duration_s": self.trajectory.duration_s,
            "window_s": self.window_s,
            "deadline_s": self.deadline_s,
            "baseline_j": self.baseline_j,
            "linear_optimal_j": self.linear_optimal_j,
            "slowed_j": self.slowed_j,
            "baseline": self.baseline,
            "saving_pct": self.honest_saving_pct,
            "linear_saving_pct": self.saving_pct,
            "slowed_saving_pct": None
            if self.slowed_j is None
            else 100.0 * (1.0 - self.energy.supply_j / self.slowed_j),
            "candidates": [c.to_json() for c in self.candidates],
            "timings_ms": dict(self.timings_ms),
            "newton_steps": self.newton_steps,
        }


@dataclass(slots=True, eq=False)
class _Trace:
    """A candidate while it is being timed."""

    name: str
    path_deg: np.ndarray | None
    trace: np.ndarray  # (n, 2) rad: the FIR-smoothed trajectory's positions
    project: Trajectory | None
    screened: TimeScaling | None = None
    timed: TimeScaling | None = None
    note: str = ""


def _reflect(points: np.ndarray, start: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """``points`` reflected about the straight line through ``start`` and ``goal``."""
    axis = (goal - start) / np.linalg.norm(goal - start)
    rel = points - start
    return np.asarray(start + 2 * np.outer(rel @ axis, axis) - rel)


def _candidates(
    robot: Robot,
    grid: Grid,
    costs: np.ndarray,
    start: tuple[int, int],
    goal: tuple[int, int],
    acceleration_limit: float,
) -> list[_Trace]:
    vmax = robot.limits.velocity_rad_s
    traces: list[_Trace] = []
    seen: list[np.ndarray] = []

    def add(name: str, path: np.ndarray) -> None:
        for k, other in enumerate(seen):
            if other.shape == path.shape and np.array_equal(other, path):
                if name not in traces[k].name.split(" = "):
                    traces[k].name += f" = {name}"
                return
        seen.append(path)
        traj = from_path(np.radians(path), velocity_limit=vmax, acceleration_limit=acceleration_limit)
        # the path to time: the grid path rounded a little wider than from_path rounds it, whose
        # corners are exactly at the acceleration limit at full speed (no room for a timing to use)
        trace = from_path(
            np.radians(path), velocity_limit=vmax, acceleration_limit=ROUNDING * acceleration_limit
        ).q
        traces.append(_Trace(name, path, trace, traj))

    for method in GRID_METHODS:
        add(method, plan(costs, grid, start, goal, method, velocity_limit_rad_s=vmax).path_deg)
        if method != "linear":
            back = plan(costs, grid, goal, start, method, velocity_limit_rad_s=vmax).path_deg[::-1]
            add(f"{method} reversed", np.ascontiguousarray(back))
    a, b = traces[0].trace[0], traces[0].trace[-1]
    for t in list(traces):
        if "linear" in t.name.split(" = ") or t.project is None:
            continue
        mirrored = _reflect(t.trace, a, b)
        if not inside(robot, mirrored) or np.allclose(mirrored, t.trace, atol=1e-9):
            continue
        name = " = ".join(f"{n} reflected" for n in t.name.split(" = "))
        p = t.project
        project: Trajectory | None = Trajectory(
            p.rate_hz, p.t, _reflect(p.q, a, b), _reflect_vectors(p.qd, a, b), _reflect_vectors(p.qdd, a, b),
            p.velocity_limit, p.acceleration_limit,
        )  # fmt: skip
        assert project is not None
        if np.max(np.abs(project.qd)) > vmax * (1 + 1e-9) or np.max(
            np.abs(project.qdd)
        ) > acceleration_limit * (1 + 1e-9):
            project = None  # reflected off the axes, its timing breaks a joint's limit
        traces.append(_Trace(name, None, mirrored, project))
    return traces


def _reflect_vectors(v: np.ndarray, start: np.ndarray, goal: np.ndarray) -> np.ndarray:
    axis = (goal - start) / np.linalg.norm(goal - start)
    return np.asarray(2 * np.outer(v @ axis, axis) - v)


def _time(
    robot: Robot, trace: np.ndarray, *, acceleration_limit: float, deadline_s: float, window_s: float,
    stations: int, rounds: int, clock: Callable[[], float],
) -> TimeScaling:  # fmt: skip
    return optimal_timing(
        robot,
        SmoothPath.through(trace),
        acceleration_limit=acceleration_limit,
        deadline_s=deadline_s,
        window_s=window_s,
        stations=stations,
        rounds=rounds,
        margin=0.001 if stations >= FINAL_STATIONS else 0.01,  # coarse profiles need more reserve
        tolerance_j=1e-6 if stations >= FINAL_STATIONS else 1e-5,
        clock=clock,
    )


def time_optimally(
    robot: Robot, trajectory: Trajectory, *, acceleration_limit: float, deadline_s: float, window_s: float
) -> TimeScaling:
    """``trajectory``'s path (its positions' trace) timed for the least supply energy over
    ``window_s``, arriving by ``deadline_s``: what a path is worth once its timing is optimal, e.g. the
    paper's path, to tell what its own timing costs from what its geometry does. Raises as
    :func:`host.timing.optimal_timing`."""
    return _time(
        robot, trajectory.q, acceleration_limit=acceleration_limit, deadline_s=deadline_s, window_s=window_s,
        stations=FINAL_STATIONS, rounds=3, clock=time.perf_counter,
    )  # fmt: skip


def optimal_motion(
    robot: Robot,
    grid: Grid,
    costs: np.ndarray,
    start: tuple[int, int],
    goal: tuple[int, int],
    *,
    acceleration_limit: float | None = None,
    deadline_s: float | None = None,
    refine: bool = True,
    clock: Callable[[], float] = time.perf_counter,
) -> OptimalMotion:
    """The motion from ``start`` to ``goal`` (grid indices on ``grid``, whose power map is
    ``costs``) that the model predicts to spend the least supply energy over the window
    :func:`host.window.window_for` of the deadline, arriving by ``deadline_s`` (default: the straight
    line's duration as :func:`host.trajectory.from_path` times it), rest to rest, under the
    robot's velocity limit, ``acceleration_limit`` (default: the robot's) and the actuators' limits.

    Raises :class:`TrajectoryError` for bad limits or a deadline no candidate can meet (the message
    says what the straight line needs), :class:`~host.errors.MotionInfeasibleError` if the arm
    cannot follow any candidate, and what :func:`host.planning.plan` raises for bad points.
    """
    began = clock()
    if acceleration_limit is None:
        acceleration_limit = robot.limits.acceleration_rad_s2
    timings: dict[str, float] = {}
    traces = _candidates(robot, grid, costs, start, goal, acceleration_limit)
    timings["plan"] = (clock() - began) * 1e3
    linear = next(t for t in traces if "linear" in t.name.split(" = "))
    assert linear.project is not None
    if start == goal:
        return _holding_still(robot, linear, deadline_s, timings, lambda: (clock() - began) * 1e3)
    deadline = linear.project.duration_s if deadline_s is None else float(deadline_s)
    if not (math.isfinite(deadline) and deadline > 0):
        raise TrajectoryError(
            f"must be a finite positive number of seconds, got {deadline:g}", setting="deadline"
        )
    window = window_for(max(deadline, linear.project.duration_s))  # covers the baseline too
    supply_quiescent = robot.actuator.supply_v * robot.actuator.quiescent_a
    hold_copper = hold_power(robot, np.radians(grid.degrees_of(np.array([goal]))[0])) - supply_quiescent

    steps = [0]  # Newton steps of every timing, for the record

    def timed(trace: np.ndarray, stations: int, rounds: int) -> TimeScaling:
        result = _time(
            robot, trace, acceleration_limit=acceleration_limit, deadline_s=deadline, window_s=window,
            stations=stations, rounds=rounds, clock=clock,
        )  # fmt: skip
        steps[0] += result.newton_steps
        return result

    t0 = clock()
    arriving = [  # each candidate as planned that arrives by the deadline, with its energies
        (t, window_energy(robot, t.project, window))
        for t in traces
        if t.project is not None and t.project.duration_s <= deadline + 1e-9
    ]
    ranked = _screened(traces, linear, {id(t): e.supply_j for t, e in arriving}, timed)
    timings["screen"] = (clock() - t0) * 1e3
    if not ranked:
        _no_motion_arrives(robot, linear, acceleration_limit, deadline)
    best = ranked[0]
    final = _reshaped(robot, best, linear, traces, acceleration_limit, timed, timings, clock, refine=refine)
    t0 = clock()
    result, chosen, floor = _finely_timed((final, best, linear), linear, timed, 3 if hold_copper > 0 else 2)
    trajectory, energy = result.trajectory, result.energy
    slowed_j: float | None = None
    slow = _slowed(robot, linear, deadline, window, acceleration_limit)
    if slow is not None:  # the straight line slowed to the deadline is a motion too
        arriving.append(slow)
        slowed_j = slow[1].supply_j
        traces.append(slow[0])
    if arriving:  # a candidate as planned is itself a motion: it stands where no timing spends less
        t, as_planned = min(arriving, key=lambda pair: pair[1].supply_j)
        if t.project is not None and as_planned.supply_j < energy.supply_j:
            trajectory, energy, chosen = t.project, as_planned, f"{t.name}, {AS_PLANNED}"
    timings["timing"] = (clock() - t0) * 1e3
    t0 = clock()
    if refine:  # the motion's path and timing refined together, from it (host.refine)
        trajectory, energy, chosen = _jointly(
            robot, trajectory, energy, chosen, acceleration_limit, deadline, window, steps
        )
    timings["joint"] = (clock() - t0) * 1e3
    baseline = window_energy(robot, linear.project, window).supply_j
    candidates = tuple(_summary(robot, t, window, deadline) for t in traces)
    timings["total"] = (clock() - began) * 1e3
    return OptimalMotion(
        trajectory,
        chosen,
        energy,
        window,
        deadline,
        baseline,
        floor,
        candidates,
        timings,
        steps[0],
        slowed_j,
    )


def _jointly(
    robot: Robot, trajectory: Trajectory, energy: WindowEnergy, chosen: str, acceleration_limit: float,
    deadline: float, window: float, steps: list[int],
) -> tuple[Trajectory, WindowEnergy, str]:  # fmt: skip
    """``trajectory`` (costing ``energy``) refined in path and timing together
    (:func:`host.refine.refined_motion`), arriving when it does, if that spends less; then the
    joints in sequence (:func:`host.shaping.sequenced`, arriving by ``deadline``), refined so on a
    coarse spline, where that spends less still (the grid's paths all move both joints at once, and
    the refinement stays in their basin: bench move #10); the Newton steps added to ``steps[0]``."""
    best = (trajectory, energy, chosen)
    joint = refined_motion(
        robot,
        trajectory,
        acceleration_limit=acceleration_limit,
        deadline_s=trajectory.duration_s,
        window_s=window,
    )
    taken = 0  # the Newton steps of the refinement whose motion is kept
    if joint is not None and joint.energy.supply_j < energy.supply_j:
        best, taken = (joint.trajectory, joint.energy, chosen + JOINTLY), joint.newton_steps
    start = sequenced(
        robot, trajectory.q[0], trajectory.q[-1], deadline, trajectory.rate_hz, acceleration_limit
    )
    second = None
    if start is not None:
        second = refined_motion(
            robot, start, acceleration_limit=acceleration_limit, deadline_s=deadline, window_s=window,
            segments=SEQUENCE_SEGMENTS, stage_steps=SEQUENCE_STEPS,
        )  # fmt: skip
    if second is not None and second.energy.supply_j < best[1].supply_j:
        best, taken = (second.trajectory, second.energy, SEQUENCED + JOINTLY), second.newton_steps
    steps[0] += taken
    return best


Timed = Callable[[np.ndarray, int, int], TimeScaling]  # a trace timed at so many stations and rounds


def _holding_still(
    robot: Robot,
    linear: _Trace,
    deadline_s: float | None,
    timings: dict[str, float],
    total_ms: Callable[[], float],
) -> OptimalMotion:
    """The answer where start and goal are the same pose: hold it until the deadline."""
    assert linear.project is not None
    still = linear.project
    energy = window_energy(robot, still, window_for(deadline_s or 0.0))
    only = Candidate(
        "linear", linear.path_deg, energy.supply_j, still.duration_s, energy.supply_j, still.duration_s,
        energy.supply_j,
    )  # fmt: skip
    timings["total"] = total_ms()
    return OptimalMotion(
        still, HOLD, energy, energy.window_s, deadline_s or 0.0, energy.supply_j, energy.supply_j,
        (only,), timings,
    )  # fmt: skip


def _screened(traces: list[_Trace], linear: _Trace, planned: dict[int, float], timed: Timed) -> list[_Trace]:
    """The candidates timed coarsely, cheapest first: those that arrive as planned, the cheapest as
    planned first, and where it cannot be timed, those it excluded (costing more than
    :data:`PLANNED_SPREAD` above it as planned). Each candidate not timed, or whose timing failed,
    keeps why in its ``note``. Raises the :class:`MotionInfeasibleError` of the last candidate the
    actuators could not follow where none could be timed."""
    infeasible: MotionInfeasibleError | None = None
    tried: set[int] = set()  # candidates whose timing was attempted

    def excluded(t: _Trace, cheapest: float) -> bool:
        return t is not linear and planned.get(id(t), 0.0) > (1 + PLANNED_SPREAD) * cheapest

    while True:  # the cheapest as planned first; should it not time, then those it excluded
        alive = [planned[id(t)] for t in traces if id(t) in planned and (id(t) not in tried or t.screened)]
        cheapest = min(alive, default=math.inf)
        todo = [t for t in traces if id(t) not in tried and not excluded(t, cheapest)]
        if not todo:
            break
        for t in todo:
            tried.add(id(t))
            try:
                t.screened = timed(t.trace, SCREEN_STATIONS, 1)
            except MotionInfeasibleError as exc:
                t.note, infeasible = str(exc), exc
            except TrajectoryError as exc:
                t.note = str(exc)
    for t in traces:
        if id(t) not in tried:
            excess = 100 * (planned[id(t)] / cheapest - 1)
            t.note = f"not timed: as planned it costs {excess:.1f}% more than the cheapest candidate"
    ranked = sorted((t for t in traces if t.screened is not None), key=lambda t: t.screened.energy.supply_j)  # type: ignore[union-attr]
    if not ranked and infeasible is not None:
        raise infeasible
    return ranked


def _no_motion_arrives(robot: Robot, linear: _Trace, acceleration_limit: float, deadline: float) -> NoReturn:
    """Raise why no candidate could be timed to arrive by ``deadline``: the straight line beyond the
    actuators as planned (:class:`MotionInfeasibleError`), or the deadline (what the line needs)."""
    if linear.path_deg is not None:  # the straight line as planned may be beyond the actuators
        checked_from_path(
            robot,
            np.radians(linear.path_deg),
            velocity_limit=robot.limits.velocity_rad_s,
            acceleration_limit=acceleration_limit,
        )
    raise TrajectoryError(
        f"no motion arrives by {deadline:.3f} s{_needs(linear.note, deadline)}", setting="deadline"
    )


def _reshaped(
    robot: Robot,
    best: _Trace,
    linear: _Trace,
    traces: list[_Trace],
    acceleration_limit: float,
    timed: Timed,
    timings: dict[str, float],
    clock: Callable[[], float],
    *,
    refine: bool,
) -> _Trace:
    """With ``refine``, ``best`` refined (its rounding, :func:`host.shaping.wider_rounding`) and
    then bent where the timing says it pays (:func:`host.shaping.bend`); each new shape is timed
    coarsely and added to ``traces``. Without, ``best`` itself (the times of the steps, 0, recorded
    all the same)."""
    t0 = clock()
    final = best

    def screen(candidate: np.ndarray) -> float:
        try:
            return timed(candidate, SCREEN_STATIONS, 1).energy.supply_j
        except (TrajectoryError, PlanningError):
            return math.inf

    if refine and best is not linear:
        refined = None
        if best.path_deg is not None and best.screened is not None:
            refined = wider_rounding(
                robot, best.path_deg, best.screened.energy.supply_j, acceleration_limit, screen, ROUNDINGS
            )
        if refined is not None:
            final = _Trace(
                f"{best.name}, {ROUNDED_FOR}{refined[0]:.3g} rad/s²", best.path_deg, refined[1], None
            )
            final.screened = timed(final.trace, SCREEN_STATIONS, 1)
            traces.append(final)
    timings["refine"] = (clock() - t0) * 1e3
    t0 = clock()
    if refine and final.screened is not None:  # the path itself, bent where the timing says it pays
        bent = bend(robot, final.trace, final.screened.energy.supply_j, screen, BEND_STEPS_DEG, BEND_BUDGET)
        if bent is not None:
            shaped = final.name + (" and " if ", " in final.name else ", ") + BENT
            final = _Trace(shaped, final.path_deg, bent, None)
            final.screened = timed(final.trace, SCREEN_STATIONS, 1)
            traces.append(final)
    timings["bend"] = (clock() - t0) * 1e3
    return final


def _finely_timed(
    order: tuple[_Trace, ...], linear: _Trace, timed: Timed, rounds: int
) -> tuple[TimeScaling, str, float]:
    """The finest timing of the first of ``order`` that times (falling back if one fails), never
    spending more than the straight line timed finely: (the timing, its candidate's name, the
    straight line's finely timed energy: the floor of every answer, inf where it was not timed)."""
    result: TimeScaling | None = None
    chosen = ""
    for t in order:
        if t.screened is None:
            continue
        try:
            t.timed = timed(t.trace, FINAL_STATIONS, rounds)
        except (TrajectoryError, PlanningError) as exc:
            t.note = str(exc)
            continue
        result, chosen = t.timed, t.name
        break
    if result is None:
        raise PlanningError("no candidate could be timed finely")
    floor = math.inf
    if linear.screened is not None:  # the straight line's optimal timing is the floor of every answer
        if linear.timed is None:
            linear.timed = timed(linear.trace, FINAL_STATIONS, rounds)
        floor = linear.timed.energy.supply_j
        if result.energy.supply_j > floor:
            chosen, result = linear.name, linear.timed
    return result, chosen, floor


def _slowed(
    robot: Robot, linear: _Trace, deadline: float, window: float, acceleration_limit: float
) -> tuple[_Trace, WindowEnergy] | None:
    """The straight line slowed uniformly to the deadline, with its energies over ``window``, or
    ``None`` where it cannot be slowed or followed."""
    if linear.path_deg is None:
        return None
    try:
        slowed = slowed_line(
            robot,
            np.radians(linear.path_deg),
            deadline,
            velocity_limit=robot.limits.velocity_rad_s,
            acceleration_limit=acceleration_limit,
        )
    except MotionInfeasibleError:
        return None
    if slowed is None:
        return None
    return _Trace(SLOWED, linear.path_deg, slowed.q, slowed), window_energy(robot, slowed, window)


# What host.timing.optimal_timing says of a path that misses its deadline: the time its speed
# profile needs, against the deadline less the filter that brings the motion to rest ("free").
_MISSES = (
    re.compile(
        r"needs (?P<need>\d+\.\d+) s under (?:the|these) limits, more than (?:the )?(?P<free>\d+\.\d+) s"
    ),
    re.compile(
        r"cannot arrive within (?P<free>\d+\.\d+) s under the limits "
        r"\(the fastest timing found takes (?P<need>\d+\.\d+) s\)"
    ),
)


def _needs(note: str, deadline: float) -> str:
    """Why the straight line misses ``deadline`` (its timing's ``note``), in the deadline's own
    terms: the profile's time plus what the end filter adds (the deadline less the time the profile
    was given)."""
    for pattern in _MISSES:
        found = pattern.search(note)
        if found is not None:
            need = float(found["need"]) + deadline - float(found["free"])
            return (
                f": the straight line needs more than {need:.3f} s under the velocity and acceleration limits"
            )
    return f" (the straight line: {note.removeprefix('deadline: ')})" if note else ""


def _summary(robot: Robot, t: _Trace, window: float, deadline: float) -> Candidate:
    project_j = project_s = None
    if t.project is not None and t.project.duration_s <= deadline + 1e-9:
        project_j, project_s = window_energy(robot, t.project, window).supply_j, t.project.duration_s
    coarse = t.screened
    return Candidate(
        t.name,
        t.path_deg,
        project_j,
        project_s,
        coarse.energy.supply_j if coarse else None,
        coarse.trajectory.duration_s if coarse else None,
        t.timed.energy.supply_j if t.timed else None,
        t.note,
    )
