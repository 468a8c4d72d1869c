"""The comparison of motions: plan each method's motion, stream it to a controller, measure it over
one window shared by every motion compared.

A comparison is a question: "be at the goal by the deadline; what does each motion cost from the
start to the deadline plus settling?" Every motion is measured by the power analyzer over the same
window (same start, same length: the deadline plus :data:`~host.window.HOLD_S`, rounded up to
whole analyzer updates); a motion that arrives early holds at the goal, and that holding counts. The
deadline defaults to the duration of the baseline, the straight path as the project times it (the
paper's: every move at the velocity limit, FIR-smoothed). A motion that cannot arrive by the
deadline is streamed and measured over a window of its own, and reported as late, not compared.

Where the deadline is later than the straight path needs, a comparison that includes the straight
path also streams it slowed uniformly to arrive at the deadline (:data:`SLOWED`,
:mod:`host.baselines`): the saving against the cheaper of the two straight lines is the
comparison's first, against the other beside it.

Planning is a step of its own: :func:`plan_comparison` returns a :class:`ComparisonPlan` (frozen, the
deadline resolved, every motion and its predicted energy); :class:`Experiment` runs one on a
controller (:mod:`host.devices`) and gives a :class:`Comparison`. ``armhost run``, ``armhost
reproduce`` and batch studies all call them; :mod:`host.api` puts the library defaults around them.
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from host.baselines import LINEAR, SLOWED, honest_baseline, slowed_line
from host.devices import Controller
from host.energy import WindowEnergy, check_motion, checked_from_path, friction, window_energy
from host.errors import HostError, MotionInfeasibleError
from host.grid import Grid
from host.optimal import MOTION_METHODS, OPTIMAL, OptimalMotion, optimal_motion
from host.planning import PlanResult, plan
from host.powermap import power_map
from host.streaming import PathSamples, PathSummary, summarize
from host.trajectory import Trajectory, check_limits
from host.window import window_for
from protocol.robot import Robot

__all__ = [
    "BASELINE",
    "PREDICTION_BOUND_PCT",
    "SLOWED",
    "Comparison",
    "ComparisonPlan",
    "Energy",
    "Experiment",
    "Motion",
    "MotionEnergy",
    "plan_comparison",
    "plan_motion",
    "prediction_error_pct",
    "prediction_ok",
    "saving_pct",
    "spent_j",
]

BASELINE = LINEAR  # the paper's baseline: its duration is the default deadline
# How far (%) a measured supply energy may be from the energy model's prediction and still be a
# measurement of the motion predicted. The model is within 1% of the rig's power analyzer on every
# motion the tests measure (tests/test_optimal.py, tests/test_cli_run.py), at worst 1.5% (the
# straight line lowering into a long hold, docs/BENCHMARKS.md), and the analyzer is within
# ±(0.05% of reading + 0.1% of range); twice the worst departure seen leaves room for those. Beyond
# it, what was measured is not what was predicted — a second host streaming to the same controller
# read 24.8% below — and a saving computed from it would not be one.
PREDICTION_BOUND_PCT = 3.0
MAX_STREAM_RATE_HZ = 1000  # setpoints per second: at most one per control tick of the default device

Index = tuple[int, int]


@dataclass(frozen=True, slots=True, eq=False)
class Motion:
    """What a method produces: the trajectory to stream; for a grid method its grid path, for the
    optimal one how it was found (:class:`~host.optimal.OptimalMotion`)."""

    method: str
    trajectory: Trajectory
    plan: PlanResult | None = None
    optimal: OptimalMotion | None = None

    @property
    def moves(self) -> int | None:
        """Grid moves of the path, or ``None`` for a motion that is not a grid path."""
        return self.plan.moves if self.plan is not None else None

    @property
    def path_deg(self) -> np.ndarray:
        """The path in degrees, ``(n, 2)``: the grid path, or the trajectory's trace."""
        if self.plan is not None:
            return self.plan.path_deg
        return np.asarray(np.degrees(self.trajectory.q))

    @property
    def grid_cost(self) -> float | None:
        return self.plan.cost if self.plan is not None else None


def plan_motion(
    robot: Robot,
    grid: Grid,
    costs: np.ndarray,
    start: Index,
    goal: Index,
    method: str,
    *,
    acceleration_limit: float | None = None,
    deadline_s: float | None = None,
) -> Motion:
    """The motion of ``method`` from ``start`` to ``goal`` (grid indices). ``optimal``: the motion
    the energy model says spends least supply energy arriving by ``deadline_s``
    (:func:`host.optimal.optimal_motion`); a grid method: its planner's path timed by
    :func:`~host.trajectory.from_path` under the robot's velocity limit and ``acceleration_limit``
    (default: the robot's). Either is checked against what the actuators can do. Raises
    ``ValueError`` for an unknown method, the planners' errors, :class:`~host.errors.TrajectoryError`
    and its :class:`~host.errors.MotionInfeasibleError` (naming the figure that limits the motion)."""
    if acceleration_limit is None:
        acceleration_limit = robot.limits.acceleration_rad_s2
    if method == OPTIMAL:
        found = optimal_motion(
            robot, grid, costs, start, goal, acceleration_limit=acceleration_limit, deadline_s=deadline_s
        )
        return Motion(method, found.trajectory, optimal=found)
    vmax = robot.limits.velocity_rad_s
    result = plan(costs, grid, start, goal, method, velocity_limit_rad_s=vmax)
    traj = checked_from_path(
        robot, np.radians(result.path_deg), velocity_limit=vmax, acceleration_limit=acceleration_limit
    )
    return Motion(method, traj, result)


@dataclass(frozen=True, slots=True)
class Energy:
    """Energies over a motion's window (J): ``supply_j`` what the supply gave (the power analyzer
    counts it), ``copper_j`` the copper loss Σ i²R in it."""

    supply_j: float
    copper_j: float


@dataclass(frozen=True, slots=True)
class MotionEnergy:
    """One motion's energies, measured on the controller and predicted by the energy model before it
    moved, under the same names; ``late``: it could not arrive by the deadline (measured over a window
    of its own, not compared)."""

    method: str
    measured: Energy
    predicted: Energy
    late: bool

    @property
    def prediction_error_pct(self) -> float:
        """How far the predicted supply energy is from the measured, percent of the measured."""
        return 100.0 * (self.predicted.supply_j / self.measured.supply_j - 1.0)


@dataclass
class Comparison:
    """What a comparison measured: per finished motion its samples and summary, in the order run.

    ``window_s`` is the window every compared motion was measured over; ``late`` the methods that
    could not arrive by the deadline (measured over windows of their own, not compared);
    ``partial`` whether the run ended before every motion was streamed.
    """

    robot: Robot
    grid: Grid
    costs: np.ndarray
    start_deg: tuple[float, float]
    goal_deg: tuple[float, float]
    motions: list[Motion]
    samples: list[PathSamples]
    summaries: list[PathSummary]
    deadline_s: float
    window_s: float
    late: list[str]
    settings: dict[str, object]
    predicted: list[WindowEnergy] = field(default_factory=list)  # the energy model's, per motion
    wall_s: float = 0.0
    device_s: float = 0.0
    partial: bool = False

    @property
    def methods(self) -> list[str]:
        return [m.method for m in self.motions]

    @property
    def energies(self) -> list[MotionEnergy]:
        """Per motion finished, in the order run: its measured and predicted energies."""
        return [
            MotionEnergy(
                s.method,
                Energy(s.energy_j, s.copper_loss_j),
                Energy(p.supply_j, p.copper_j),
                s.method in self.late,
            )
            for s, p in zip(self.summaries, self.predicted, strict=True)
        ]

    @property
    def baseline(self) -> str:
        """The baseline the saving is given against first: the cheaper straight line measured
        (:func:`host.baselines.honest_baseline`)."""
        return honest_baseline(spent_j(self.summaries, self.late))

    def saving_pct(self, *, copper: bool = False, baseline: str | None = None) -> float | None:
        """The first motion's saving against ``baseline`` (default: :attr:`baseline`) over the shared
        window (percent), in supply energy or in copper loss (:func:`saving_pct`)."""
        predicted = [p.supply_j for p in self.predicted] if self.predicted else None
        return saving_pct(
            self.summaries,
            self.late,
            copper=copper,
            baseline=baseline or self.baseline,
            predicted_j=predicted,
        )


def prediction_error_pct(measured_j: float, predicted_j: float | None) -> float | None:
    """How far the prediction is from the measurement, percent of the measurement (``None``: no
    prediction)."""
    return None if predicted_j is None else 100.0 * (predicted_j / measured_j - 1.0)


def prediction_ok(measured_j: float, predicted_j: float | None) -> bool | None:
    """Whether ``measured_j`` is within :data:`PREDICTION_BOUND_PCT` of the model's ``predicted_j``
    (``None``: no prediction to judge by)."""
    error = prediction_error_pct(measured_j, predicted_j)
    return None if error is None else abs(error) <= PREDICTION_BOUND_PCT


def saving_pct(
    summaries: list[PathSummary],
    late: list[str],
    *,
    copper: bool = False,
    baseline: str = BASELINE,
    predicted_j: Sequence[float | None] | None = None,
) -> float | None:
    """The first path's saving against ``baseline`` (percent), in supply energy or in copper loss;
    ``None`` if either is missing, late, not followed within its tracking bound, or measured beyond
    :data:`PREDICTION_BOUND_PCT` of its ``predicted_j`` (the model's supply energy per path, in the
    order of ``summaries``, if given), or the first is the baseline."""
    by = {s.method: s for s in summaries}
    if not summaries:
        return None
    main = summaries[0].method
    if baseline not in by or main == baseline or main in late or baseline in late:
        return None
    if by[main].tracking_ok is False or by[baseline].tracking_ok is False:
        return None  # a saving computed from a path that was not followed is not a saving
    if predicted_j is not None:
        ok = {s.method: prediction_ok(s.energy_j, p) for s, p in zip(summaries, predicted_j, strict=True)}
        if ok[main] is False or ok[baseline] is False:
            return None  # nor one from a measurement that is not of the motion predicted
    if copper:
        return 100.0 * (1.0 - by[main].copper_loss_j / by[baseline].copper_loss_j)
    return 100.0 * (1.0 - by[main].energy_j / by[baseline].energy_j)


def spent_j(summaries: list[PathSummary], late: list[str]) -> dict[str, float | None]:
    """Supply energy by method, ``None`` for a path that is late or was not followed."""
    return {s.method: None if s.method in late or s.tracking_ok is False else s.energy_j for s in summaries}


Progress = Callable[[str, float], None]


@dataclass(frozen=True, slots=True, eq=False)
class ComparisonPlan:
    """A comparison planned and not yet run: every motion of ``methods`` (the first is the one
    judged) from ``start`` to ``goal`` (grid indices), with the deadline resolved (``deadline_s``: the
    one asked for, or the baseline's duration), the window every motion arriving by it is measured
    over (``window_s``), and the energy model's prediction of each motion over its window
    (``predicted``). Made by :func:`plan_comparison`; run by :class:`Experiment`."""

    robot: Robot
    grid: Grid
    costs: np.ndarray
    start: Index
    goal: Index
    methods: tuple[str, ...]
    motions: tuple[Motion, ...]
    predicted: tuple[WindowEnergy, ...]
    acceleration_limit: float
    stream_rate: int
    deadline_s: float
    window_s: float
    planning_s: float  # wall time the planning took

    def arrives(self, motion: Motion) -> bool:
        """Whether ``motion`` is at the goal by the deadline."""
        return motion.trajectory.duration_s <= self.deadline_s + 1e-9

    def window_of(self, motion: Motion) -> float:
        """The window ``motion`` is measured over: the shared one, or its own if it is late."""
        return self.window_s if self.arrives(motion) else window_for(motion.trajectory.duration_s)

    @property
    def late(self) -> list[str]:
        return [m.method for m in self.motions if not self.arrives(m)]

    def every(self, motion: Motion) -> int:
        """Trajectory samples per setpoint at the stream rate."""
        return max(1, round(motion.trajectory.rate_hz / self.stream_rate))

    @property
    def start_deg(self) -> tuple[float, float]:
        p = self.grid.degrees_of(np.array([self.start]))
        return float(p[0, 0]), float(p[0, 1])

    @property
    def goal_deg(self) -> tuple[float, float]:
        p = self.grid.degrees_of(np.array([self.goal]))
        return float(p[0, 0]), float(p[0, 1])


def plan_comparison(
    robot: Robot,
    grid: Grid,
    start: Index,
    goal: Index,
    methods: Sequence[str],
    *,
    acceleration_limit: float | None = None,
    stream_rate: int = 100,
    deadline_s: float | None = None,
) -> ComparisonPlan:
    """Plan a comparison of ``methods`` (each once, in order; the first is judged) from ``start`` to
    ``goal`` (grid indices), before anything is streamed, so that a motion that cannot be planned
    costs no run. ``acceleration_limit`` defaults to the robot's
    (:attr:`~protocol.robot.JointLimits.acceleration_rad_s2`), ``deadline_s`` to the baseline's
    duration. Raises ``ValueError`` for no or an unknown method, :class:`~host.errors.HostError` for a
    bad setting (its :attr:`~host.errors.HostError.setting` says which) and the planners' errors
    (:class:`~host.errors.MotionInfeasibleError` naming the method in
    :attr:`~host.errors.HostError.method`)."""
    began = time.perf_counter()
    methods = list(dict.fromkeys(methods))
    if not methods:
        raise ValueError("no method to compare")
    if not 1 <= stream_rate <= MAX_STREAM_RATE_HZ:
        raise HostError(f"must be 1..{MAX_STREAM_RATE_HZ} Hz, got {stream_rate}", setting="stream rate")
    amax = robot.limits.acceleration_rad_s2 if acceleration_limit is None else acceleration_limit
    check_limits(robot.limits.velocity_rad_s, amax)
    unknown = [m for m in methods if m not in MOTION_METHODS]
    if unknown:
        raise ValueError(f"unknown method {unknown[0]!r}; choose from {', '.join(MOTION_METHODS)}")
    if deadline_s is not None and not (math.isfinite(deadline_s) and deadline_s > 0):
        raise HostError(f"must be a positive number of seconds, got {deadline_s:g}", setting="deadline")
    ends = np.radians(grid.degrees_of(np.array([start, goal])))
    rest = np.zeros_like(ends)
    check_motion(robot, ends, rest, rest, np.full(2, np.nan))  # can it hold start and goal?
    planner = _Planner(robot, grid, power_map(robot, grid), start, goal, amax, asked=methods)
    # the baseline first: its duration is the default deadline, which the optimal motion needs
    baseline = planner.motion(BASELINE, deadline_s)
    deadline = baseline.trajectory.duration_s if deadline_s is None else float(deadline_s)
    window = window_for(deadline)
    motions = [baseline if m == BASELINE else planner.motion(m, deadline) for m in methods]
    if BASELINE in methods:  # the honest baseline beside the paper's, where there is time to slow
        slowed = planner.slowed(baseline, deadline)
        if slowed is not None:
            at = methods.index(BASELINE) + 1
            methods.insert(at, SLOWED)
            motions.insert(at, slowed)
    predicted = [
        window_energy(
            robot, m.trajectory, window if _arrives(m, deadline) else window_for(m.trajectory.duration_s)
        )
        for m in motions
    ]
    return ComparisonPlan(
        robot=robot,
        grid=grid,
        costs=planner.costs,
        start=start,
        goal=goal,
        methods=tuple(methods),
        motions=tuple(motions),
        predicted=tuple(predicted),
        acceleration_limit=amax,
        stream_rate=stream_rate,
        deadline_s=deadline,
        window_s=window,
        planning_s=time.perf_counter() - began,
    )


def _arrives(motion: Motion, deadline_s: float) -> bool:
    return motion.trajectory.duration_s <= deadline_s + 1e-9


@dataclass(frozen=True, slots=True, eq=False)
class _Planner:
    """Plans one method's motion of a comparison, its errors said of the method."""

    robot: Robot
    grid: Grid
    costs: np.ndarray
    start: Index
    goal: Index
    acceleration_limit: float
    asked: list[str]

    def motion(self, method: str, deadline_s: float | None) -> Motion:
        try:
            return plan_motion(
                self.robot,
                self.grid,
                self.costs,
                self.start,
                self.goal,
                method,
                acceleration_limit=self.acceleration_limit,
                deadline_s=deadline_s,
            )
        except MotionInfeasibleError as exc:
            if method == BASELINE and BASELINE not in self.asked:
                raise self._baseline_refused(exc) from exc
            raise exc.about(method) from exc

    def slowed(self, baseline: Motion, deadline_s: float) -> Motion | None:
        """The straight line slowed uniformly to the deadline (:func:`host.baselines.slowed_line`), or
        ``None`` where the deadline leaves it no time to slow."""
        if baseline.plan is None:
            raise ValueError("the baseline is a grid path")
        try:
            traj = slowed_line(
                self.robot,
                np.radians(baseline.plan.path_deg),
                deadline_s,
                velocity_limit=self.robot.limits.velocity_rad_s,
                acceleration_limit=self.acceleration_limit,
            )
        except MotionInfeasibleError as exc:  # slower needs less torque: only a hold it cannot bear
            raise exc.about(SLOWED) from exc
        return None if traj is None else Motion(SLOWED, traj, baseline.plan)

    def _baseline_refused(self, exc: MotionInfeasibleError) -> MotionInfeasibleError:
        """Why a comparison that did not ask for the baseline cannot be made: it is planned all the
        same (its duration is the default deadline), so say so, and name the acceleration limit where
        a lower one would do."""
        what = f"the straight path ({BASELINE}), which every comparison plans first (its duration is the "
        what += "default deadline)"
        detail = str(exc).removeprefix("the arm cannot follow this motion: ")
        if "the largest acceleration limit this path allows" in detail:
            return MotionInfeasibleError(
                f"at {self.acceleration_limit:g} rad/s² the motors cannot drive {what}: {detail}",
                setting="acceleration limit",
            )
        return MotionInfeasibleError(f"{what}: the arm cannot follow it: {detail}")


class Experiment:
    """A :class:`ComparisonPlan` being run: :meth:`run` streams its motions to a controller in order;
    :meth:`result` gives what finished, also after a failure or an interrupt (``partial``)."""

    def __init__(self, plan: ComparisonPlan) -> None:
        self.plan = plan
        self.finished: list[PathSamples] = []  # the samples of each motion streamed, in order
        self.controller: Controller | None = None  # the last one :meth:`run` streamed to
        self._began = time.perf_counter()

    @property
    def motions(self) -> tuple[Motion, ...]:
        return self.plan.motions

    @property
    def deadline_s(self) -> float:
        return self.plan.deadline_s

    @property
    def window_s(self) -> float:
        return self.plan.window_s

    def run(self, controller: Controller, progress: Progress | None = None) -> Comparison:
        """Stream every motion not yet finished to ``controller`` and measure it; raises
        :class:`~host.errors.StreamError` (what finished before stays in :attr:`finished`)."""
        plan = self.plan
        self.controller = controller
        for motion in plan.motions[len(self.finished) :]:
            report = (lambda f, m=motion.method: progress(m, f)) if progress else None
            self.finished.append(
                controller.run_path(
                    motion.trajectory,
                    method=motion.method,
                    every=plan.every(motion),
                    window_s=plan.window_of(motion),
                    resistance_ohm=plan.robot.actuator.resistance_ohm,
                    progress=report,
                    feed_forward=functools.partial(friction, plan.robot),
                )
            )
        return self.result()

    def result(self) -> Comparison:
        """The comparison of the motions that finished so far (``partial`` if not all did)."""
        plan, controller = self.plan, self.controller
        done = list(plan.motions[: len(self.finished)])
        settings: dict[str, object] = {
            "velocity_limit_rad_s": plan.robot.limits.velocity_rad_s,
            "acceleration_limit_rad_s2": plan.acceleration_limit,
            "stream_rate_hz": plan.stream_rate,
            "deadline_s": plan.deadline_s,
            "transport": controller.link if controller is not None else None,
        }
        if len(done) < len(plan.motions):
            settings["partial"] = True
        return Comparison(
            robot=plan.robot,
            grid=plan.grid,
            costs=plan.costs,
            start_deg=plan.start_deg,
            goal_deg=plan.goal_deg,
            motions=done,
            samples=list(self.finished),
            summaries=[summarize(s) for s in self.finished],
            deadline_s=plan.deadline_s,
            window_s=plan.window_s,
            late=[m.method for m in done if not plan.arrives(m)],
            settings=settings,
            predicted=list(plan.predicted[: len(done)]),
            wall_s=plan.planning_s + time.perf_counter() - self._began,
            device_s=controller.device_s if controller is not None else 0.0,
            partial=len(done) < len(plan.motions),
        )
