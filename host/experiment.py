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

``armhost run``, ``armhost reproduce`` and batch studies all call :class:`Experiment`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from host.baselines import LINEAR, SLOWED, honest_baseline, slowed_line
from host.devices import Controller
from host.energy import WindowEnergy, check_motion, checked_from_path, window_energy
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
    "Experiment",
    "Motion",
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
    acceleration_limit: float,
    deadline_s: float | None = None,
) -> Motion:
    """The motion of ``method`` from ``start`` to ``goal`` (grid indices). ``optimal``: the motion
    the energy model says spends least supply energy arriving by ``deadline_s``
    (:func:`host.optimal.optimal_motion`); a grid method: its planner's path timed by
    :func:`~host.trajectory.from_path` under the robot's velocity limit and ``acceleration_limit``.
    Either is checked against what the actuators can do. Raises ``ValueError`` for an unknown method,
    the planners' errors, :class:`~host.errors.TrajectoryError` and its
    :class:`~host.errors.MotionInfeasibleError` (naming the figure that limits the motion)."""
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


@dataclass
class Experiment:
    """A comparison of ``methods`` (the first is the one judged) from ``start`` to ``goal``.

    Every motion is planned when the experiment is made, before anything is streamed, so a motion
    that cannot be planned costs no run. :meth:`run` streams them to a controller in order;
    :meth:`result` gives what finished, also after a failure or an interrupt (``partial``).
    """

    robot: Robot
    grid: Grid
    start: Index
    goal: Index
    methods: list[str]
    acceleration_limit: float
    stream_rate: int = 100
    deadline_s: float | None = None
    motions: list[Motion] = field(init=False)
    finished: list[PathSamples] = field(init=False, default_factory=list)

    def __post_init__(self) -> None:
        if not self.methods:
            raise ValueError("no method to compare")
        if not 1 <= self.stream_rate <= MAX_STREAM_RATE_HZ:
            raise HostError(f"stream rate: must be 1..{MAX_STREAM_RATE_HZ} Hz, got {self.stream_rate}")
        self.methods = list(dict.fromkeys(self.methods))  # each once, in order
        vmax = self.robot.limits.velocity_rad_s
        check_limits(vmax, self.acceleration_limit)
        unknown = [m for m in self.methods if m not in MOTION_METHODS]
        if unknown:
            raise ValueError(f"unknown method {unknown[0]!r}; choose from {', '.join(MOTION_METHODS)}")
        if self.deadline_s is not None and not (math.isfinite(self.deadline_s) and self.deadline_s > 0):
            raise HostError(f"deadline: must be a positive number of seconds, got {self.deadline_s:g}")
        self.began = time.perf_counter()
        ends = np.radians(self.grid.degrees_of(np.array([self.start, self.goal])))
        rest = np.zeros_like(ends)
        check_motion(self.robot, ends, rest, rest, np.full(2, np.nan))  # can it hold start and goal?
        self.costs = power_map(self.robot, self.grid)
        # the baseline first: its duration is the default deadline, which the optimal motion needs
        baseline = self._plan(BASELINE)
        if self.deadline_s is None:
            self.deadline_s = baseline.trajectory.duration_s
        self.window_s = window_for(self.deadline_s)
        self.motions = [baseline if m == BASELINE else self._plan(m) for m in self.methods]
        if BASELINE in self.methods:  # the honest baseline beside the paper's, where there is time to slow
            slowed = self._slowed(baseline)
            if slowed is not None:
                self.methods.insert(self.methods.index(BASELINE) + 1, SLOWED)
                self.motions.insert(self.methods.index(SLOWED), slowed)
        self.predicted = [
            window_energy(
                self.robot,
                m.trajectory,
                self.window_s if self.arrives(m) else window_for(m.trajectory.duration_s),
            )
            for m in self.motions
        ]

    def _slowed(self, baseline: Motion) -> Motion | None:
        """The straight line slowed uniformly to the deadline (:func:`host.baselines.slowed_line`), or
        ``None`` where the deadline leaves it no time to slow."""
        assert self.deadline_s is not None and baseline.plan is not None
        try:
            traj = slowed_line(
                self.robot,
                np.radians(baseline.plan.path_deg),
                self.deadline_s,
                velocity_limit=self.robot.limits.velocity_rad_s,
                acceleration_limit=self.acceleration_limit,
            )
        except MotionInfeasibleError as exc:  # slower needs less torque: only a hold it cannot bear
            raise MotionInfeasibleError(f"{SLOWED}: {exc}") from exc
        return None if traj is None else Motion(SLOWED, traj, baseline.plan)

    def _plan(self, method: str) -> Motion:
        try:
            return plan_motion(
                self.robot,
                self.grid,
                self.costs,
                self.start,
                self.goal,
                method,
                acceleration_limit=self.acceleration_limit,
                deadline_s=self.deadline_s,
            )
        except MotionInfeasibleError as exc:
            if method == BASELINE and BASELINE not in self.methods:
                raise MotionInfeasibleError(self._baseline_refused(exc)) from exc
            raise MotionInfeasibleError(f"{method}: {exc}") from exc

    def _baseline_refused(self, exc: MotionInfeasibleError) -> str:
        """Why a comparison that did not ask for the baseline cannot be made: it is planned all the
        same (its duration is the default deadline), so say so, and name the acceleration limit where
        a lower one would do."""
        what = f"the straight path ({BASELINE}), which every comparison plans first (its duration is the "
        what += "default deadline)"
        detail = str(exc).removeprefix("the arm cannot follow this motion: ")
        if "the largest acceleration limit this path allows" in detail:
            return (
                f"acceleration limit: at {self.acceleration_limit:g} rad/s² the motors cannot drive {what}: "
                f"{detail}"
            )
        return f"{what}: the arm cannot follow it: {detail}"

    def arrives(self, motion: Motion) -> bool:
        """Whether ``motion`` is at the goal by the deadline."""
        assert self.deadline_s is not None
        return motion.trajectory.duration_s <= self.deadline_s + 1e-9

    @property
    def late(self) -> list[str]:
        return [m.method for m in self.motions if not self.arrives(m)]

    def every(self, motion: Motion) -> int:
        """Trajectory samples per setpoint at the stream rate."""
        return max(1, round(motion.trajectory.rate_hz / self.stream_rate))

    def run(self, controller: Controller, progress: Progress | None = None) -> Comparison:
        """Stream every motion to ``controller`` and measure it; raises
        :class:`~host.errors.StreamError` (what finished before stays in :attr:`finished`)."""
        resistance = self.robot.actuator.resistance_ohm
        self.controller = controller
        for motion in self.motions[len(self.finished) :]:
            window = self.window_s if self.arrives(motion) else window_for(motion.trajectory.duration_s)
            report = (lambda f, m=motion.method: progress(m, f)) if progress else None
            self.finished.append(
                controller.run_path(
                    motion.trajectory,
                    method=motion.method,
                    every=self.every(motion),
                    window_s=window,
                    resistance_ohm=resistance,
                    progress=report,
                )
            )
        return self.result()

    def result(self) -> Comparison:
        """The comparison of the motions that finished so far (``partial`` if not all did)."""
        assert self.deadline_s is not None
        done = self.motions[: len(self.finished)]
        controller = getattr(self, "controller", None)
        settings: dict[str, object] = {
            "velocity_limit_rad_s": self.robot.limits.velocity_rad_s,
            "acceleration_limit_rad_s2": self.acceleration_limit,
            "stream_rate_hz": self.stream_rate,
            "deadline_s": self.deadline_s,
            "transport": controller.link if controller is not None else None,
        }
        if len(done) < len(self.motions):
            settings["partial"] = True
        p0 = self.grid.degrees_of(np.array([self.start, self.goal]))
        return Comparison(
            robot=self.robot,
            grid=self.grid,
            costs=self.costs,
            start_deg=(float(p0[0, 0]), float(p0[0, 1])),
            goal_deg=(float(p0[1, 0]), float(p0[1, 1])),
            motions=done,
            samples=list(self.finished),
            summaries=[summarize(s) for s in self.finished],
            deadline_s=self.deadline_s,
            window_s=self.window_s,
            late=[m.method for m in done if not self.arrives(m)],
            settings=settings,
            predicted=self.predicted[: len(done)],
            wall_s=time.perf_counter() - self.began,
            device_s=controller.device_s if controller is not None else 0.0,
            partial=len(done) < len(self.motions),
        )
