"""Streaming a trajectory to a controller and summarising what came back.

:func:`stream` drives a connected :class:`~protocol.session.HostClient`: it schedules the
trajectory's samples at device ticks, lets flow control pace them, collects telemetry and power
analyzer readings, and stops the arm at the end. :func:`summarize` turns the collected samples into
the per-path figures; ``armhost run`` prints them and ``armhost replay`` recomputes them with the
same function from a recording, so the two agree exactly.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from host.errors import StreamError
from host.trajectory import Trajectory
from host.window import HOLD_S
from protocol.errors import ProtocolError
from protocol.messages import AnalyzerFlags, AnalyzerReading, JointInfo, Message, Telemetry
from protocol.session import HostClient

__all__ = [
    "FeedForward",
    "PathSamples",
    "PathSummary",
    "StreamError",
    "interpolation_error",
    "move_to",
    "stream",
    "summarize",
    "tracking_bound",
]


FeedForward = Callable[[np.ndarray], np.ndarray]
"""The torques (N·m, shape ``(n, 2)``: θ1, θ2) each setpoint adds to the device's computed torque, of
the joint velocities the setpoints carry (rad/s, ``(n, 2)``): what the device's model of the arm
leaves out. ``armhost run`` feeds the joints' friction forward (:func:`host.energy.friction`): the
firmware's computed torque has none, so without it the position loop took up friction by lagging,
and a joint held through another's motion was partly carried by friction and the gearbox's band
(the host's model up to 1.6% above the analyzer, issue 19)."""


@dataclass
class PathSamples:
    """Everything a run of one path leaves behind, in plain arrays (what a recording stores)."""

    method: str
    rate_hz: float  # device control rate
    start_tick: int
    end_tick: int  # the trajectory's last sample
    window_end_tick: int  # end plus the settling time: the energy window is [start, window_end]
    resistance_ohm: float
    planned_t: np.ndarray
    planned_q: np.ndarray  # (n, 3) rad
    telemetry_tick: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    position: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    velocity: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    current: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    supply_power: np.ndarray = field(default_factory=lambda: np.zeros(0))
    saturated: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.uint8))  # bit j: joint j
    reading_tick: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    reading_power: np.ndarray = field(default_factory=lambda: np.zeros(0))
    reading_energy: np.ndarray = field(default_factory=lambda: np.zeros(0))
    reading_flags: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.uint8))  # AnalyzerFlags
    submitted: int = 0
    applied: int = 0
    retransmissions: int = 0
    tracking_bound_rad: float = math.nan  # the error the loop stays within if it follows (tracking_bound)
    device_events: list[str] = field(default_factory=list)  # the controller's own log, where it is in reach


def tracking_bound(info: JointInfo | None, *, acceleration_limit: float, velocity_limit: float,
                   control_rate_hz: float) -> float:  # fmt: skip
    """The largest tracking error (rad) of a device that follows a trajectory under these limits,
    from the position loop it announces (NaN if it announces none).

    The computed-torque loop's error obeys ë + 2ζωn ė + ωn² e = w, w the acceleration its model
    misses. Critically damped or more (ζ ≥ 1) its impulse response is never negative, so
    |e| ≤ max|w| / ωn² — and the worst a trajectory within the limits can make it miss is its whole
    acceleration, ``acceleration_limit``. On top of that the loop lags by its latency plus the one
    tick between sampling and telemetry, during which the arm moves at most ``velocity_limit``. An
    error beyond this bound means the arm was not following: saturated, or too heavy for its motors.
    """
    if info is None or not (info.natural_frequency > 0) or not (info.damping >= 1.0):
        return math.nan
    lag_s = (info.latency_ticks + 1) / control_rate_hz
    return acceleration_limit / info.natural_frequency**2 + velocity_limit * lag_s


def interpolation_error(trajectory: Trajectory, every: int) -> float:
    """How far (rad) the device's linear interpolation between every ``every``-th sample departs
    from the trajectory: the reference the device follows at that stream rate."""
    sent = trajectory.sample(every)
    return float(
        max(
            np.max(np.abs(np.interp(trajectory.t, sent.t, sent.q[:, j]) - trajectory.q[:, j]), initial=0.0)
            for j in range(trajectory.q.shape[1])
        )
    )


@dataclass(frozen=True, slots=True)
class PathSummary:
    method: str
    energy_j: float  # supply energy over the window, from the power analyzer
    copper_loss_j: float  # Σ i²R over the window, from the telemetered currents
    duration_s: float  # the trajectory
    window_s: float
    max_tracking_error_rad: float
    setpoints: int
    applied: int
    tracking_bound_rad: float = math.nan  # NaN: the device announced no loop to derive it from
    saturated_s: float = 0.0  # time with some joint at its current or duty limit, while the plan ran
    over_range_s: float = 0.0  # time of the window in analyzer intervals over range (energy under-read)

    @property
    def tracking_ok(self) -> bool | None:
        """Whether the arm followed its path within the bound (``None``: no bound to judge by)."""
        if math.isnan(self.tracking_bound_rad):
            return None
        return self.max_tracking_error_rad <= self.tracking_bound_rad

    def to_json(self) -> dict[str, object]:
        return {
            "method": self.method,
            "energy_j": self.energy_j,
            "copper_loss_j": self.copper_loss_j,
            "duration_s": self.duration_s,
            "window_s": self.window_s,
            "max_tracking_error_rad": self.max_tracking_error_rad,
            "tracking_bound_rad": None if math.isnan(self.tracking_bound_rad) else self.tracking_bound_rad,
            "tracking_ok": self.tracking_ok,
            "saturated_s": self.saturated_s,
            "analyzer_over_range_s": self.over_range_s,
            "setpoints": self.setpoints,
            "applied": self.applied,
        }


def summarize(s: PathSamples) -> PathSummary:
    """The figures of one path from its samples (a pure function of them)."""
    if len(s.reading_tick) < 2 or len(s.telemetry_tick) < 2:
        raise StreamError(f"{s.method}: too few telemetry or analyzer samples to summarise")
    # energy: the analyzer's integral between the readings that bracket the window
    first = int(np.searchsorted(s.reading_tick, s.start_tick, side="right")) - 1
    last = int(np.searchsorted(s.reading_tick, s.window_end_tick, side="left"))
    first = max(first, 0)
    last = min(last, len(s.reading_tick) - 1)
    energy = float(s.reading_energy[last] - s.reading_energy[first])
    window_s = float(s.reading_tick[last] - s.reading_tick[first]) / s.rate_hz
    # copper loss: telemetered currents, rectangle rule at the telemetry period
    inside = (s.telemetry_tick >= s.reading_tick[first]) & (s.telemetry_tick < s.reading_tick[last])
    period = float(np.median(np.diff(s.telemetry_tick))) / s.rate_hz
    copper = float(np.sum(s.current[inside] ** 2) * s.resistance_ohm * period)
    # tracking: telemetered positions against the plan at the same ticks, while the plan runs
    moving = (s.telemetry_tick >= s.start_tick) & (s.telemetry_tick <= s.end_tick)
    t = (s.telemetry_tick[moving] - s.start_tick) / s.rate_hz
    planned = np.stack([np.interp(t, s.planned_t, s.planned_q[:, j]) for j in range(3)], axis=1)
    error = float(np.max(np.abs(s.position[moving] - planned))) if len(t) else 0.0
    saturated = s.saturated[moving] if len(s.saturated) == len(s.telemetry_tick) else np.zeros(0)
    # the analyzer's own -OL-: an interval whose input exceeded the range was clipped, under-read
    over = 0.0
    if len(s.reading_flags) == len(s.reading_tick):
        flagged = (s.reading_flags[first + 1 : last + 1] & int(AnalyzerFlags.OVER_RANGE)) != 0
        over = float(np.sum(np.diff(s.reading_tick[first : last + 1])[flagged])) / s.rate_hz
    return PathSummary(
        s.method,
        energy,
        copper,
        float(s.planned_t[-1]),
        window_s,
        error,
        s.submitted,
        s.applied,
        s.tracking_bound_rad,
        float(np.count_nonzero(saturated) * period),
        over,
    )


def stream(
    client: HostClient,
    trajectory: Trajectory,
    *,
    method: str,
    resistance_ohm: float,
    every: int = 10,
    lead_s: float = 0.05,
    window_s: float | None = None,
    timeout_s: float = 60.0,
    progress: Callable[[float], None] | None = None,
    feed_forward: FeedForward | None = None,
) -> PathSamples:
    """Stream ``trajectory`` (2 joints: θ1, θ2; θ0 held at 0) to a connected, enabled device.

    ``every``: one setpoint per ``every`` trajectory samples (the device interpolates); each carries
    the torque ``feed_forward`` gives for its velocities (none if ``None``). The energy
    window starts with the trajectory and lasts ``window_s`` (default: the trajectory plus
    :data:`HOLD_S` of holding), rounded up to whole analyzer updates; the arm holds at the end of the
    trajectory for the rest of it. Raises ``ValueError`` for a window shorter than the trajectory,
    :class:`StreamError` if the device faults or falls silent, or the link fails.
    """
    window_s = _window_of(trajectory, window_s)
    info = client.info
    if info is None:
        raise StreamError("not connected")
    rate = float(info.control_rate_hz)
    bound = tracking_bound(
        client.joint_info,
        acceleration_limit=trajectory.acceleration_limit,
        velocity_limit=trajectory.velocity_limit,
        control_rate_hz=rate,
    )
    _check_before_streaming(client, trajectory, every, bound, method)
    telemetry: list[Telemetry] = []
    readings: list[AnalyzerReading] = []
    device_tick = [-1]

    def collect(message: Message) -> None:
        if isinstance(message, Telemetry):
            telemetry.append(message)
            device_tick[0] = message.tick
        elif isinstance(message, AnalyzerReading):
            readings.append(message)

    unsubscribe = client.subscribe(collect)
    try:
        client.wait_until(lambda: device_tick[0] >= 0 and len(readings) >= 2, timeout=2.0)
        start, period = _window_start(readings, device_tick[0] + round(lead_s * rate), method)
        first = client.submitted
        applied_before = client.applied
        _submit(client, trajectory, every, start, rate, feed_forward)
        end = start + round(trajectory.duration_s * rate)
        window_end = start + _whole(max(round(window_s * rate), end - start), period)
        total = max(1, window_end - start)

        def reached(tick: int) -> Callable[[], bool]:
            def check() -> bool:
                if progress is not None and device_tick[0] >= 0:
                    progress(min(1.0, max(0.0, (device_tick[0] - start) / total)))
                return client.acked >= client.submitted and device_tick[0] >= tick

            return check

        # stream to the end (the device then holds by itself), stop, keep measuring while it holds
        client.wait_until(reached(end + round(0.01 * rate)), timeout=timeout_s + trajectory.duration_s)
        submitted = client.submitted - first
        client.stop()  # the stream has run dry by now (the device holds); this also fences it off
        applied = client.applied - applied_before  # exact: the STOP's result carries the count
        client.wait_until(reached(window_end + round(0.06 * rate)), timeout=timeout_s + window_s)
    except (ProtocolError, OSError) as exc:  # the device or the link, not a bug here
        raise StreamError(f"{method}: streaming failed: {exc}") from exc
    finally:
        unsubscribe()
    return PathSamples(
        method=method,
        rate_hz=rate,
        start_tick=start,
        end_tick=end,
        window_end_tick=window_end,
        resistance_ohm=resistance_ohm,
        planned_t=trajectory.t.copy(),
        planned_q=np.column_stack([np.zeros(len(trajectory.t)), trajectory.q]),
        telemetry_tick=np.array([m.tick for m in telemetry], dtype=np.int64),
        position=np.array([m.position for m in telemetry], dtype=np.float64).reshape(-1, 3),
        velocity=np.array([m.velocity for m in telemetry], dtype=np.float64).reshape(-1, 3),
        current=np.array([m.current for m in telemetry], dtype=np.float64).reshape(-1, 3),
        supply_power=np.array([m.supply_power for m in telemetry], dtype=np.float64),
        saturated=np.array([m.saturated for m in telemetry], dtype=np.uint8),
        reading_tick=np.array([m.tick for m in readings], dtype=np.int64),
        reading_power=np.array([m.power for m in readings], dtype=np.float64),
        reading_energy=np.array([m.energy for m in readings], dtype=np.float64),
        reading_flags=np.array([int(m.flags) for m in readings], dtype=np.uint8),
        submitted=submitted,
        applied=applied,
        retransmissions=client.retransmissions,
        tracking_bound_rad=bound,
    )


def _window_of(trajectory: Trajectory, window_s: float | None) -> float:
    """``window_s``, by default the trajectory plus :data:`HOLD_S`; ``ValueError`` if it is shorter
    than the trajectory."""
    if window_s is None:
        return trajectory.duration_s + HOLD_S
    if not window_s >= trajectory.duration_s:
        raise ValueError(
            f"window {window_s:g} s is shorter than the trajectory ({trajectory.duration_s:g} s)"
        )
    return window_s


def _window_start(readings: list[AnalyzerReading], earliest: int, method: str) -> tuple[int, int]:
    """The tick the path and its energy window start at, the first analyzer update from ``earliest``
    on, and the analyzer's update period in ticks. The window starts and ends on analyzer updates,
    so that it spans whole readings and has the same length for paths of the same duration, whatever
    phase the host comes in at (a window stretched to the bracketing readings varied by up to two
    update intervals). Raises :class:`StreamError` for readings out of order."""
    period = readings[-1].tick - readings[-2].tick
    if period <= 0:
        raise StreamError(
            f"{method}: analyzer readings out of order (ticks {readings[-2].tick}, {readings[-1].tick})"
        )
    return readings[-1].tick + _whole(earliest - readings[-1].tick, period), period


def _submit(
    client: HostClient,
    trajectory: Trajectory,
    every: int,
    start: int,
    rate: float,
    feed_forward: FeedForward | None,
) -> None:
    """Submit one setpoint per ``every`` samples of ``trajectory`` (θ0 held at 0), its first at
    device tick ``start``, at ``rate`` ticks per second, with ``feed_forward``'s torques."""
    samples = trajectory.sample(every)
    torques = np.zeros_like(samples.qd) if feed_forward is None else np.asarray(feed_forward(samples.qd))
    for k in range(len(samples.t)):
        q, qd, tau = samples.q[k], samples.qd[k], torques[k]
        client.submit(
            start + round(samples.t[k] * rate),
            (0.0, float(q[0]), float(q[1])),
            (0.0, float(qd[0]), float(qd[1])),
            (0.0, float(tau[0]), float(tau[1])),
        )


def _check_before_streaming(
    client: HostClient, trajectory: Trajectory, every: int, bound: float, method: str
) -> None:
    """Refuse, before a setpoint is sent, a stream the device would reject or could not follow: a
    setpoint beyond the limits it announced, or setpoints so far apart that its linear interpolation
    between them leaves the trajectory by more than the tracking bound."""
    limits = client.limits
    if limits is not None:
        for q, qd in zip(trajectory.q, trajectory.qd, strict=True):
            code = limits.check((0.0, float(q[0]), float(q[1])), (0.0, float(qd[0]), float(qd[1])))
            if code is not None:
                raise StreamError(
                    f"{method}: refused before streaming: the trajectory reaches θ = "
                    f"({math.degrees(q[0]):.3f}°, {math.degrees(q[1]):.3f}°) at {math.degrees(qd[0]):.1f}, "
                    f"{math.degrees(qd[1]):.1f} °/s, beyond the limits the device announced"
                )
    if math.isnan(bound):
        return
    departs = interpolation_error(trajectory, every)
    if departs > bound:
        rate = trajectory.rate_hz / every
        needed = next(
            (
                trajectory.rate_hz / k
                for k in range(every - 1, 0, -1)
                if interpolation_error(trajectory, k) <= bound
            ),
            trajectory.rate_hz,
        )
        raise StreamError(
            f"at {rate:g} setpoints/s the device's linear interpolation between them leaves "
            f"the {method} trajectory by up to {math.degrees(departs):.2f}°, more than the "
            f"{math.degrees(bound):.2f}° it can be tracked to: stream at least {math.ceil(needed)} "
            "setpoints/s",
            setting="stream rate",
        )


def _whole(ticks: int, period: int) -> int:
    """``ticks`` rounded up to a whole number of ``period``."""
    return -(-ticks // period) * period


def move_to(
    client: HostClient,
    target: tuple[float, float],
    *,
    velocity_limit: float,
    acceleration_limit: float,
    tolerance: float = 1e-3,
    settle_s: float = 0.3,
    timeout_s: float = 30.0,
) -> PathSamples | None:
    """Bring the arm (θ1, θ2, radians) to ``target`` from wherever telemetry says it is, and let it
    settle there: the unmeasured move before a path on a controller that is already running. Returns
    what the move left behind, or ``None`` if the arm was already there."""
    from host.trajectory import from_path

    where: list[Telemetry] = []

    def collect(message: Message) -> None:
        if isinstance(message, Telemetry):
            where.append(message)

    unsubscribe = client.subscribe(collect)
    try:
        client.wait_until(lambda: bool(where), timeout=2.0)
    except (ProtocolError, OSError) as exc:
        raise StreamError(f"no telemetry from the device: {exc}") from exc
    finally:
        unsubscribe()
    reported = where[-1].position
    if client.limits is not None:  # a pose reported just beyond a limit is planned from the limit
        reported = client.limits.clamp(reported)
    current = np.array(reported[1:3])
    if float(np.max(np.abs(current - np.array(target)))) <= tolerance:
        return None
    traj = from_path(
        np.array([current, target]), velocity_limit=velocity_limit, acceleration_limit=acceleration_limit
    )
    return stream(
        client,
        traj,
        method="move to start",
        resistance_ohm=1.0,
        window_s=traj.duration_s + settle_s,
        timeout_s=timeout_s,
    )
