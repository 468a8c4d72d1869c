"""Trajectories: limits never exceeded, at rest at both ends, the end point exact, on any path."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from host.errors import HostError
from host.trajectory import MAX_RAMP_S, TrajectoryError, check_limits, from_path

moves = st.lists(st.tuples(st.integers(-1, 1), st.integers(-1, 1)).filter(lambda m: m != (0, 0)), max_size=60)


@settings(max_examples=200, deadline=None)
@given(
    moves,
    st.sampled_from([0.5, 1.0, 2.0]),
    st.floats(1.0, 3.0),
    st.floats(5.0, 60.0),
    st.sampled_from([250.0, 1000.0]),
)
def test_limits_hold_on_any_grid_path(
    moves: list[tuple[int, int]], step_deg: float, vmax: float, amax: float, rate: float
) -> None:
    steps = np.array(moves, dtype=float).reshape(-1, 2)
    path = np.radians(step_deg) * np.vstack([[0.0, 0.0], np.cumsum(steps, axis=0)])
    traj = from_path(path, velocity_limit=vmax, acceleration_limit=amax, rate_hz=rate)
    assert np.max(np.abs(traj.qd)) <= vmax * (1 + 1e-9)
    assert np.max(np.abs(traj.qdd)) <= amax * (1 + 1e-9)
    assert np.all(traj.qd[0] == 0) and np.all(traj.qd[-1] == 0)
    assert np.all(traj.qdd[0] == 0) and np.all(traj.qdd[-1] == 0)
    np.testing.assert_array_equal(traj.q[0], path[0])
    np.testing.assert_array_equal(traj.q[-1], path[-1])
    # positions are the integral of the velocities (trapezoid of the sampled velocities)
    np.testing.assert_allclose(
        np.diff(traj.q, axis=0) * rate, 0.5 * (traj.qd[:-1] + traj.qd[1:]), atol=amax / rate
    )
    if moves:
        w1 = math.ceil(2 * vmax / amax * rate)
        expected = len(moves) * math.radians(step_deg) / vmax + (w1 + round(w1 * 0.25)) / rate
        assert traj.duration_s == pytest.approx(expected, abs=3 / rate)


def test_corner_is_smoothed_like_fig_8b() -> None:
    k = np.arange(91)
    v_path = np.radians(np.stack([k, np.where(k <= 45, k, 90 - k)], axis=1))
    traj = from_path(v_path, velocity_limit=2.1, acceleration_limit=20.0)
    peak = np.degrees(np.max(traj.q[:, 1]))
    assert 30 < peak < 45  # the corner at 45° is cut
    assert traj.duration_s == pytest.approx(90 * math.radians(1) / 2.1 + 0.21 + 0.053, abs=0.002)
    assert np.max(np.abs(traj.qdd)) == pytest.approx(20.0, rel=1e-9)  # the reversal uses all of it


def test_sampling_for_the_stream() -> None:
    traj = from_path(np.radians([[0, 0], [1, 1], [2, 2]]), velocity_limit=2.1, acceleration_limit=20.0)
    stream = traj.sample(10)
    assert stream.rate_hz == 100.0 and stream.t[-1] == traj.t[-1]
    np.testing.assert_array_equal(stream.q[-1], traj.q[-1])


@pytest.mark.parametrize(
    ("path", "kwargs", "match"),
    [
        (np.zeros((0, 2)), {}, "n ≥ 1"),
        (np.radians([[0, 0], [1, 0], [3, 0]]), {}, "not all the same size"),
        (np.radians([[0, 0], [1, 0]]), {"velocity_limit": 0.0}, "positive"),
        (np.radians([[0, 0], [1, 0]]), {"velocity_limit": math.inf}, "velocity limit: must be a finite"),
        (np.radians([[0, 0], [1, 0]]), {"acceleration_limit": math.inf}, "must be a finite positive"),
        (np.radians([[0, 0], [1, 0]]), {"acceleration_limit": math.nan}, "must be a finite positive"),
        (np.radians([[0, 0], [1, 0]]), {"acceleration_limit": -1.0}, "must be a finite positive"),
        (np.radians([[0, 0], [1, 0]]), {"acceleration_limit": 1e-6}, r"would take 2\.1e\+06 s"),
        (np.radians([[0, 0], [1, 0]]), {"rate_hz": math.inf}, "rate: must be a finite"),
    ],
)
def test_bad_input(path: np.ndarray, kwargs: dict[str, float], match: str) -> None:
    options = {"velocity_limit": 2.1, "acceleration_limit": 20.0, **kwargs}
    with pytest.raises(TrajectoryError, match=match):
        from_path(path, **options)


def test_acceleration_floor_bounds_the_filter() -> None:
    """At the least acceleration allowed the trajectory is as long as the ramps allow and no longer;
    just below it, nothing is built (1e-6 rad/s² once asked for a 31 GiB box filter)."""
    vmax, rate = 2.1, 1000.0
    floor = vmax / MAX_RAMP_S
    path = np.radians([[0, 0], [1, 0]])
    traj = from_path(path, velocity_limit=vmax, acceleration_limit=floor * (1 + 1e-9), rate_hz=rate)
    w1 = math.ceil(2 * MAX_RAMP_S * rate)
    assert traj.duration_s == pytest.approx(math.radians(1) / vmax + 1.25 * w1 / rate, abs=3 / rate)
    assert np.max(np.abs(traj.qdd)) <= floor * (1 + 1e-9)
    with pytest.raises(TrajectoryError, match=rf"the least allowed is {floor:g} rad/s²"):
        from_path(path, velocity_limit=vmax, acceleration_limit=floor * 0.99)
    with pytest.raises(TrajectoryError, match=r"^--acceleration-limit: "):
        check_limits(vmax, floor * 0.99, what="--acceleration-limit")


def test_trajectory_error_is_in_the_host_tree() -> None:
    with pytest.raises(HostError):
        check_limits(2.1, 0.0)
    assert issubclass(TrajectoryError, ValueError)
