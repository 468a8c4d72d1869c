"""The baselines: the straight line slowed uniformly to a later deadline, and the comparison and
plan reporting the saving against the cheaper straight line first, the other beside it."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from host.baselines import LINEAR, SLOWED, honest_baseline, slowed_line
from host.cli import main
from host.energy import window_energy
from host.grid import Grid
from host.planning import plan
from host.powermap import power_map
from host.trajectory import from_path, path_duration_s
from host.window import window_for
from protocol.robot import Robot

VMAX, AMAX = 2.1, 20.0


def straight(robot: Robot, grid: Grid, start: tuple[float, float], goal: tuple[float, float]) -> np.ndarray:
    costs = power_map(robot, grid)
    found = plan(
        costs, grid, grid.index_of(start, "s"), grid.index_of(goal, "g"), "linear", velocity_limit_rad_s=VMAX
    )
    return np.asarray(np.radians(found.path_deg))


@settings(max_examples=60, deadline=None, derandomize=True)
@given(
    n=st.integers(2, 120),
    step_deg=st.sampled_from([0.5, 1.0, 2.0]),
    v=st.floats(0.1, 3.0),
    a=st.floats(1.0, 60.0),
    axes=st.sampled_from([(1, 0), (0, 1), (1, 1), (1, -1)]),
)
def test_path_duration_is_what_from_path_builds(
    n: int, step_deg: float, v: float, a: float, axes: tuple[int, int]
) -> None:
    path = np.radians(np.outer(np.arange(n), axes) * step_deg)
    built = from_path(path, velocity_limit=v, acceleration_limit=a)
    assert path_duration_s(path, velocity_limit=v, acceleration_limit=a) == pytest.approx(
        built.duration_s, abs=1e-12
    )


@pytest.mark.parametrize("factor", [1.2, 1.5, 2.0, 3.0])
def test_the_slowed_line_arrives_at_the_deadline_under_lower_limits(
    robot: Robot, grid_1deg: Grid, factor: float
) -> None:
    path = straight(robot, grid_1deg, (90, 0), (0, 0))
    fast = from_path(path, velocity_limit=VMAX, acceleration_limit=AMAX)
    deadline = fast.duration_s * factor
    slow = slowed_line(robot, path, deadline, velocity_limit=VMAX, acceleration_limit=AMAX)
    assert slow is not None
    # at the deadline to within a sample (the filters' lengths are whole samples), never after it
    assert deadline - 1e-3 - 1e-9 <= slow.duration_s <= deadline + 1e-9
    assert np.array_equal(slow.q[0], fast.q[0]) and np.array_equal(slow.q[-1], fast.q[-1])
    # slowed uniformly by r ≈ T/T': speeds r×, accelerations r²× the straight line's
    r = fast.duration_s / slow.duration_s
    assert np.max(np.abs(slow.qd)) == pytest.approx(r * np.max(np.abs(fast.qd)), rel=0.01)
    assert np.max(np.abs(slow.qdd)) == pytest.approx(r * r * np.max(np.abs(fast.qdd)), rel=0.03)
    # the same path: every slowed sample lies on the straight joint line from start to goal
    direction = (fast.q[-1] - fast.q[0]) / np.linalg.norm(fast.q[-1] - fast.q[0])
    rel = slow.q - slow.q[0]
    assert np.max(np.abs(rel - np.outer(rel @ direction, direction))) < 1e-12


def test_no_slowed_line_where_the_deadline_is_the_straight_lines(robot: Robot, grid_1deg: Grid) -> None:
    path = straight(robot, grid_1deg, (0, 0), (90, 0))
    fast = from_path(path, velocity_limit=VMAX, acceleration_limit=AMAX)
    for deadline in (fast.duration_s, fast.duration_s + 0.0005, fast.duration_s - 0.2):
        assert slowed_line(robot, path, deadline, velocity_limit=VMAX, acceleration_limit=AMAX) is None


def test_lowering_slowly_is_cheaper_than_hurrying_and_holding_raising_is_not(
    robot: Robot, grid_1deg: Grid
) -> None:
    """The physics the baseline rule rests on: lowering to the horizontal, the straight line that
    hurries holds the dear horizontal arm for the rest of the window; raising to upright, it holds
    the cheap upright one, and slowing only spends longer in the dear poses on the way."""
    for (start, goal), slower_is_cheaper in ((((90, 0), (0, 0)), True), (((0, 0), (90, 0)), False)):
        path = straight(robot, grid_1deg, start, goal)
        fast = from_path(path, velocity_limit=VMAX, acceleration_limit=AMAX)
        window = window_for(1.5)
        slow = slowed_line(robot, path, 1.5, velocity_limit=VMAX, acceleration_limit=AMAX)
        assert slow is not None
        slow_j, fast_j = (
            window_energy(robot, slow, window).supply_j,
            window_energy(robot, fast, window).supply_j,
        )
        assert (slow_j < fast_j) is slower_is_cheaper
        expected = SLOWED if slower_is_cheaper else LINEAR
        assert honest_baseline({LINEAR: fast_j, SLOWED: slow_j}) == expected
    assert honest_baseline({LINEAR: 1.0}) == LINEAR
    assert honest_baseline({LINEAR: 1.0, SLOWED: None}) == LINEAR  # a slowed line not compared


def test_run_at_a_later_deadline_gives_the_saving_against_the_cheaper_straight_line_first(
    capsys: pytest.CaptureFixture[str],
) -> None:
    argv = ["run", "--start", "90,0", "--goal", "0,0", "--compare", "linear", "--deadline", "1.5"]
    assert main([*argv, "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    paths = {p["method"]: p for p in doc["paths"]}
    assert list(paths) == ["optimal", LINEAR, SLOWED]
    slow, fast, best = paths[SLOWED], paths[LINEAR], paths["optimal"]
    assert slow["arrives_by_deadline"] and slow["tracking_ok"] and slow["prediction_ok"]
    assert (
        1.499 - 1e-9 <= slow["duration_s"] <= 1.5 and slow["window_s"] == fast["window_s"] == best["window_s"]
    )
    assert (
        slow["energy_j"] < fast["energy_j"]
    )  # measured: waiting on the way beats holding the horizontal arm
    assert doc["baseline"] == SLOWED
    assert doc["saving_pct"] == pytest.approx(100 * (1 - best["energy_j"] / slow["energy_j"]))
    assert doc["slowed_saving_pct"] == doc["saving_pct"]
    assert doc["linear_saving_pct"] == pytest.approx(100 * (1 - best["energy_j"] / fast["energy_j"]))
    assert 0 < doc["saving_pct"] < doc["linear_saving_pct"]
    assert main(argv) == 0
    lines = capsys.readouterr().out.splitlines()
    savings = [line for line in lines if line.startswith("saving of optimal against")]
    assert len(savings) == 2
    assert savings[0].startswith(f"saving of optimal against the cheaper straight line, {SLOWED} (slowed")
    assert savings[1].startswith(f"saving of optimal against {LINEAR} (at the velocity limit")


def test_run_at_the_default_deadline_has_one_baseline(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", "--start", "0,0", "--goal", "90,0", "--compare", "linear", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert [p["method"] for p in doc["paths"]] == ["optimal", LINEAR]
    assert doc["baseline"] == LINEAR and doc["saving_pct"] == doc["linear_saving_pct"]
    assert doc["slowed_saving_pct"] is None


def test_plan_at_a_later_deadline_prints_the_slowed_line(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["plan", "--start", "90,0", "--goal", "0,0", "--deadline", "1.5", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["baseline"] == SLOWED and doc["slowed_j"] < doc["baseline_j"]
    assert doc["saving_pct"] == pytest.approx(100 * (1 - doc["energy_j"] / doc["slowed_j"]))
    assert doc["energy_j"] <= doc["slowed_j"]  # never above the straight line slowed
    assert main(["plan", "--start", "90,0", "--goal", "0,0", "--deadline", "1.5"]) == 0
    out = capsys.readouterr().out
    assert out.index("vs slowed line") < out.index("vs linear ")
