"""Planners against independent references: a plain Dijkstra written here, scikit-image's MCP,
and brute force over every move sequence; plus the paper's move as computed checks."""

from __future__ import annotations

import heapq
import itertools

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from skimage.graph import MCP

from host.errors import GridError
from host.grid import Grid
from host.planning import METHODS, PlanResult, plan
from host.planning.equal_time import equal_time
from host.planning.linear import linear
from host.planning.search import search
from host.powermap import power_map
from protocol.robot import Robot

MOVES = [(dr, dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1) if (dr, dc) != (0, 0)]


def reference_dijkstra(costs: np.ndarray, start: tuple[int, int], goal: tuple[int, int]) -> float:
    """Textbook Dijkstra on the node-weighted 8-connected grid; cost includes start and goal."""
    rows, cols = costs.shape
    dist = {start: float(costs[start])}
    heap = [(dist[start], start)]
    done = set()
    while heap:
        d, node = heapq.heappop(heap)
        if node in done:
            continue
        done.add(node)
        if node == goal:
            return d
        for dr, dc in MOVES:
            nxt = (node[0] + dr, node[1] + dc)
            if 0 <= nxt[0] < rows and 0 <= nxt[1] < cols:
                nd = d + float(costs[nxt])
                if nd < dist.get(nxt, np.inf):
                    dist[nxt] = nd
                    heapq.heappush(heap, (nd, nxt))
    raise AssertionError("grid is connected")


def mcp_cost(costs: np.ndarray, start: tuple[int, int], goal: tuple[int, int]) -> float:
    mcp = MCP(costs, fully_connected=True)
    cumulative, _ = mcp.find_costs([start], [goal])
    return float(cumulative[goal])


def assert_valid_path(path: np.ndarray, costs: np.ndarray, start, goal, cost: float) -> None:
    assert path.dtype == np.int64 and path.ndim == 2 and path.shape[1] == 2
    assert tuple(path[0]) == tuple(start) and tuple(path[-1]) == tuple(goal)
    assert np.all(path >= 0) and np.all(path < costs.shape)
    steps = np.abs(np.diff(path, axis=0))
    assert np.all(steps.max(axis=1) == 1), "every move goes to one of the 8 neighbours"
    assert np.isclose(costs[path[:, 0], path[:, 1]].sum(), cost, rtol=1e-12, atol=1e-300)


# Small maps with zeros, plateaus and ties: values drawn from a few levels, or any non-negative float.
levels = st.sampled_from([0.0, 0.0, 1.0, 1.0, 2.0, 0.5, 3.25])
values = st.one_of(levels, st.floats(0.0, 1e3, allow_nan=False, allow_infinity=False))


@st.composite
def maps_with_endpoints(draw, max_side: int = 9):
    shape = draw(st.tuples(st.integers(1, max_side), st.integers(1, max_side)))
    costs = draw(arrays(np.float64, shape, elements=values))
    start = (draw(st.integers(0, shape[0] - 1)), draw(st.integers(0, shape[1] - 1)))
    goal = (draw(st.integers(0, shape[0] - 1)), draw(st.integers(0, shape[1] - 1)))
    return costs, start, goal


@settings(max_examples=400, deadline=None)
@given(maps_with_endpoints())
def test_exact_equals_reference_dijkstra_and_mcp(case) -> None:
    costs, start, goal = case
    path, cost, expanded = search(costs, start, goal)
    reference = reference_dijkstra(costs, start, goal)
    assert cost == pytest.approx(reference, rel=1e-9, abs=1e-12)
    assert cost == pytest.approx(mcp_cost(costs, start, goal), rel=1e-9, abs=1e-12)
    assert_valid_path(path, costs, start, goal, cost)
    assert 1 <= expanded <= costs.size


@settings(max_examples=200, deadline=None)
@given(maps_with_endpoints())
def test_heuristic_and_paper_rule_keep_the_minimum(case) -> None:
    # With node costs the first discovery of a node is already optimal, so the paper's stopping rule
    # finds the minimum too; the heuristic only prunes.
    costs, start, goal = case
    _, exact, expanded = search(costs, start, goal)
    for kwargs in ({"heuristic": False}, {"stop_on_discovery": True}):
        path, cost, _ = search(costs, start, goal, **kwargs)
        assert cost == pytest.approx(exact, rel=1e-9, abs=1e-12)
        assert_valid_path(path, costs, start, goal, cost)
    _, _, plain = search(costs, start, goal, heuristic=False)
    assert expanded <= plain


def brute_force_equal_time(costs: np.ndarray, start, goal) -> float:
    """Minimum ΣW over every sequence of exactly Chebyshev-distance moves that ends at the goal."""
    k = max(abs(goal[0] - start[0]), abs(goal[1] - start[1]))
    best = np.inf
    for seq in itertools.product(MOVES, repeat=k):
        r, c = start
        total = float(costs[r, c])
        for dr, dc in seq:
            r, c = r + dr, c + dc
            if not (0 <= r < costs.shape[0] and 0 <= c < costs.shape[1]):
                break
            total += float(costs[r, c])
        else:
            if (r, c) == tuple(goal):
                best = min(best, total)
    return best


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(maps_with_endpoints(max_side=6))
def test_equal_time_equals_brute_force(case) -> None:
    costs, start, goal = case
    assume(max(abs(goal[0] - start[0]), abs(goal[1] - start[1])) <= 4)
    path, cost, _ = equal_time(costs, start, goal)
    assert cost == pytest.approx(brute_force_equal_time(costs, start, goal), rel=1e-9, abs=1e-12)
    assert len(path) - 1 == max(abs(goal[0] - start[0]), abs(goal[1] - start[1]))
    assert_valid_path(path, costs, start, goal, cost)


@settings(max_examples=150, deadline=None)
@given(maps_with_endpoints())
def test_linear_is_a_straight_valid_path(case) -> None:
    costs, start, goal = case
    path, cost, _ = linear(costs, start, goal)
    assert len(path) - 1 == max(abs(goal[0] - start[0]), abs(goal[1] - start[1]))
    assert_valid_path(path, costs, start, goal, cost)
    # every node lies within half a step of the straight segment, in each coordinate
    t = np.linspace(0.0, 1.0, len(path))[:, None]
    ideal = np.array(start) + t * (np.array(goal) - np.array(start))
    assert np.all(np.abs(path - ideal) <= 0.5 + 1e-12)


# --- the paper's move, (0°, 0°) → (90°, 0°) at 1° (docs/REFERENCES.md gives the figures) -----------


def paper_move(robot: Robot, method: str) -> PlanResult:
    grid = Grid.for_robot(robot, "1")
    costs = power_map(robot, grid)
    start, goal = grid.index_of(("0", "0"), "start"), grid.index_of(("90", "0"), "goal")
    return plan(costs, grid, start, goal, method, velocity_limit_rad_s=robot.limits.velocity_rad_s)


def test_paper_move_exact(robot: Robot) -> None:
    result = paper_move(robot, "exact")
    assert result.moves == 114
    assert result.cost == pytest.approx(0.037809, abs=5e-7)
    p1, p2 = result.peak_deg()
    assert abs(p1 - 57) <= 1 and abs(p2 - 57) <= 1
    assert result.duration_s == pytest.approx(114 * np.radians(1) / 2.1)
    deg = result.path_deg
    ends = power_at(robot, deg[0]) + power_at(robot, deg[-1])
    assert result.intermediate_cost == pytest.approx(result.cost - ends, rel=1e-12)


def power_at(robot: Robot, point_deg: np.ndarray) -> float:
    grid = Grid.for_robot(robot, "1")
    return float(power_map(robot, grid)[grid.index_of((point_deg[0], point_deg[1]), "p")])


def test_paper_move_paper_rule_same_cost(robot: Robot) -> None:
    exact, paper = paper_move(robot, "exact"), paper_move(robot, "paper")
    assert paper.cost == pytest.approx(exact.cost, rel=1e-12)
    assert paper.nodes_expanded > exact.nodes_expanded  # no heuristic: it settles more nodes


def test_paper_move_equal_time_is_fig_8a(robot: Robot) -> None:
    result = paper_move(robot, "equal-time")
    assert result.moves == 90
    assert result.cost == pytest.approx(0.039019, abs=5e-7)
    deg = result.path_deg
    assert [45.0, 45.0] in deg.tolist()
    assert result.peak_deg() == (45.0, 45.0)
    expected = [[k, k if k <= 45 else 90 - k] for k in range(91)]  # up the diagonal and back
    assert deg.tolist() == expected


def test_paper_move_linear(robot: Robot) -> None:
    result = paper_move(robot, "linear")
    assert result.moves == 90
    assert result.cost == pytest.approx(0.049056, abs=5e-7)
    assert np.all(result.path_deg[:, 1] == 0.0)


def test_paper_move_ordering(robot: Robot) -> None:
    costs = {m: paper_move(robot, m).cost for m in METHODS}
    assert costs["exact"] <= costs["equal-time"] < costs["linear"]


def test_exact_at_tenth_degree_matches_mcp(robot: Robot) -> None:
    grid = Grid.for_robot(robot, "0.1")
    costs = power_map(robot, grid)
    start, goal = grid.index_of(("0", "0"), "s"), grid.index_of(("90", "0"), "g")
    _, cost, expanded = search(costs, start, goal)
    assert cost == pytest.approx(mcp_cost(costs, start, goal), rel=1e-9)
    assert expanded < costs.size // 4  # the lower bound prunes most of the grid


def test_deterministic(robot: Robot) -> None:
    a, b = paper_move(robot, "exact"), paper_move(robot, "exact")
    np.testing.assert_array_equal(a.path, b.path)


# --- bad input ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("bad", [-1.0, np.nan, np.inf])
def test_bad_costs_are_rejected(bad: float) -> None:
    costs = np.ones((4, 4))
    costs[2, 1] = bad
    with pytest.raises(ValueError, match=r"finite and non-negative"):
        search(costs, (0, 0), (3, 3))
    grid = Grid.create((0, 3), (0, 3), "1")
    for method in METHODS:
        with pytest.raises(ValueError, match=r"finite and non-negative"):
            plan(costs, grid, (0, 0), (3, 3), method, velocity_limit_rad_s=1.0)


def test_bad_arguments_are_rejected() -> None:
    costs = np.ones((4, 4))
    grid = Grid.create((0, 3), (0, 3), "1")
    with pytest.raises(ValueError, match="unknown method"):
        plan(costs, grid, (0, 0), (3, 3), "fastest", velocity_limit_rad_s=1.0)
    with pytest.raises(GridError, match="goal"):
        plan(costs, grid, (0, 0), (4, 0), "exact", velocity_limit_rad_s=1.0)
    with pytest.raises(ValueError, match="shape"):
        plan(np.ones((5, 4)), grid, (0, 0), (3, 3), "exact", velocity_limit_rad_s=1.0)
    with pytest.raises(IndexError):
        search(costs, (0, 0), (0, 9))
    with pytest.raises(ValueError, match="2-D float64"):
        search(np.ones(4), (0, 0), (0, 3))  # type: ignore[arg-type]


def test_start_equals_goal() -> None:
    costs = np.arange(9.0).reshape(3, 3)
    grid = Grid.create((0, 2), (0, 2), "1")
    for method in METHODS:
        result = plan(costs, grid, (1, 1), (1, 1), method, velocity_limit_rad_s=1.0)
        assert result.moves == 0 and result.cost == 4.0 and result.intermediate_cost == 0.0
