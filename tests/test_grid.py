"""Grid geometry: exact divisibility, exact point lookup, axis values."""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from host.errors import GridError
from host.grid import MAX_NODES, Grid, exact_decimal
from protocol.robot import Robot


def test_default_grid_shapes(robot: Robot) -> None:
    assert Grid.for_robot(robot, "1").shape == (181, 361)
    assert Grid.for_robot(robot, "0.1").shape == (1801, 3601)
    assert Grid.for_robot(robot, "30").shape == (7, 13)
    assert Grid.for_robot(robot).step == 1


@pytest.mark.parametrize("step", ["0.7", "7", "0.13", "200"])
def test_step_must_divide(robot: Robot, step: str) -> None:
    with pytest.raises(GridError, match="does not divide"):
        Grid.for_robot(robot, step)


@pytest.mark.parametrize("step", ["0", "-1", "nan", "inf", "abc"])
def test_step_must_be_positive_number(robot: Robot, step: str) -> None:
    with pytest.raises(GridError):
        Grid.for_robot(robot, step)


def test_points_are_found_exactly(robot: Robot) -> None:
    grid = Grid.for_robot(robot, "0.1")
    assert grid.index_of(("57.3", "-0.1"), "p") == (573, 1799)
    assert grid.index_of((90.0, 0.0), "p") == (900, 1800)
    assert grid.index_of(("180", "180"), "p") == (1800, 3600)
    with pytest.raises(GridError, match=r"p: θ1 = 57\.35° is not on the 0\.1° grid \(nearest: 57\.4°\)"):
        grid.index_of(("57.35", "0"), "p")
    with pytest.raises(GridError, match="outside the grid"):
        grid.index_of(("0", "180.1"), "p")


@given(st.integers(0, 1800), st.integers(0, 3600))
def test_axis_values_are_the_nearest_doubles(i: int, j: int) -> None:
    grid = Grid.create((0, 180), (-180, 180), "0.1")
    assert grid.theta1_deg()[i] == float(Fraction(i, 10))
    assert grid.theta2_deg()[j] == float(Fraction(j - 1800, 10))
    assert grid.index_of((grid.theta1_deg()[i], grid.theta2_deg()[j]), "p") == (i, j)


def test_degrees_of(robot: Robot) -> None:
    grid = Grid.for_robot(robot, "1")
    np.testing.assert_array_equal(grid.degrees_of(np.array([[0, 0], [90, 180]])), [[0, -180], [90, 0]])


def test_exact_decimal() -> None:
    assert exact_decimal("0.1", "x") == Fraction(1, 10)
    assert exact_decimal(0.1, "x") == Fraction(1, 10)
    with pytest.raises(GridError, match="x: 'nan' is not a finite number"):
        exact_decimal("nan", "x")


def test_node_cap_allows_the_finest_default_step_and_refuses_finer(robot: Robot) -> None:
    assert Grid.for_robot(robot, "0.05").shape == (3601, 7201)  # 26 M nodes: allowed
    with pytest.raises(GridError) as info:
        Grid.for_robot(robot, "0.01")
    assert str(info.value) == (
        f"step: 0.01° makes a 18001 × 36001 grid of 648,054,001 nodes, more than the {MAX_NODES:,} "
        "a plan may use (memory); use a coarser step"
    )


def test_node_cap_boundary() -> None:
    rows = 5000
    cols = MAX_NODES // rows
    assert Grid.create((0, rows - 1), (0, cols - 1), "1").shape == (rows, cols)  # exactly the cap
    with pytest.raises(GridError, match=f"{rows} × {cols + 1} grid of {rows * (cols + 1):,} nodes"):
        Grid.create((0, rows - 1), (0, cols), "1")
