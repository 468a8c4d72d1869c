"""A reference optimum over path and timing together, and the default motion's gap to it on the rig.

For each bench move and deadline, the default motion (``armhost run``'s ``optimal``) and the
straight lines are planned and streamed by :class:`host.experiment.Experiment` to the in-process
virtual controller ``armhost run`` uses (firmware, motors, arm, power analyzer). The reference is
the optimal-control problem itself — min over the joint trajectory of the supply energy over the
run's window, rest to rest, arriving by the deadline, under the velocity, acceleration, duty and
current limits — transcribed directly (joint accelerations piecewise constant on a uniform grid of
about 15 ms, the power at each interval's midpoint) and solved by IPOPT through CasADi from
several starts: the default's own trajectory, the straight line slowed to the deadline, and the
straight line with the elbow dipped below and above both ends. The model is the host's
(:mod:`host.energy`), its two kinks smoothed for the solver: Coulomb friction as the host smooths
it, and the gearbox law (η driving, 1/η back-driven) switched on the sign of ``τ·tanh(ω/ε)``
smoothed over 0.2 mN·m (the host's own blend, ``max(0, −tanh(sgn(τ)·ω/ε))``, nests a sign in a
tanh and a max, and IPOPT did not converge on it in 1,500 iterations). Every solution is sampled
at 1 kHz and scored by the host's exact model (:func:`host.energy.window_energy`) over the run's
window; the best is streamed through the same rig, and the gap is what the power analyzer
measured.

The gap is given in joules and in points of saving: ``100·(E_default − E_reference) / E_linear``
(linear, the paper's straight line, measured over the same window), the figure issue 19 bounds at
0.5. The planner's time is the default motion's own (:attr:`host.optimal.OptimalMotion.timings_ms`),
the reference's the wall time of every start's solve::

    .venv/bin/python bench/bench_reference.py [--only N] [--json FILE] [--cache FILE]

``--cache`` keeps each move's reference trajectory (its 1 kHz positions) in a JSON file: a re-run
finds it there, streams it through the rig again without solving, and re-plans only the default.

Needs the ``bench`` extra (``pip install -e '.[bench]'``: CasADi, which bundles IPOPT).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import time
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from host.baselines import LINEAR, SLOWED, slowed_line
from host.devices import VirtualController
from host.energy import COULOMB_SPEED, GEARBOX_SPEED, check_trajectory, friction, window_energy
from host.errors import HostError
from host.experiment import Experiment, plan_comparison
from host.grid import Grid
from host.optimal import OPTIMAL
from host.planning import plan
from host.powermap import power_map
from host.streaming import summarize
from host.trajectory import Trajectory, from_positions, path_duration_s
from protocol.robot import Robot, load_robot

# (start, goal, what it is, deadline as a multiple of the straight line's): at least 10 at the
# default deadline and 5 at 1.5 times it
MOVES: list[tuple[tuple[float, float], tuple[float, float], str, float]] = [
    ((0, 0), (90, 0), "the paper's move", 1.0),
    ((90, 0), (0, 0), "lowering", 1.0),
    ((20, -120), (160, 30), "issue 19's move", 1.0),
    ((45, 90), (45, -90), "elbow flip", 1.0),
    ((120, -60), (60, 60), "elbow flip, shoulder back", 1.0),
    ((90, 90), (0, -90), "lowering, elbow flip", 1.0),
    ((175, 0), (5, 0), "near the limits, shoulder sweep", 1.0),
    ((60, -170), (120, 170), "near the elbow's limits", 1.0),
    ((10, 170), (170, -170), "near every limit", 1.0),
    ((30, 30), (150, -30), "over the top", 1.0),
    ((150, 20), (100, -140), "high, elbow folds", 1.0),
    ((20, -120), (160, 30), "issue 19's move", 1.5),
    ((90, 0), (0, 0), "lowering", 1.5),
    ((90, 90), (0, -90), "lowering, elbow flip", 1.5),
    ((45, 90), (45, -90), "elbow flip", 1.5),
    ((175, 0), (5, 0), "near the limits, shoulder sweep", 1.5),
]
ACCELERATION_LIMIT = load_robot().limits.acceleration_rad_s2  # the robot file's default
STREAM_RATE = 100
INTERVAL_S = 0.015  # the collocation's grid, about


@dataclass
class Row:
    """One bench move: the rig's figures (J) and the gap."""

    start: tuple[float, float]
    goal: tuple[float, float]
    what: str
    deadline_s: float
    window_s: float
    linear_j: float
    slowed_j: float | None
    default_j: float
    default_predicted_j: float
    default_chosen: str
    reference_j: float
    reference_predicted_j: float
    reference_model_j: float  # the best start's, as the host model scores it
    reference_start: str
    gap_j: float
    gap_points: float
    model_gap_points: float  # the same in the host's model: the default's prediction less the reference's
    planner_s: float
    reference_s: float
    default_prediction_pct: float
    reference_prediction_pct: float
    followed: bool
    straight_prediction_pct: float  # the worse of the straight lines' (linear, slowed where run)


def collocate(
    robot: Robot,
    start: np.ndarray,
    goal: np.ndarray,
    guess: np.ndarray,
    *,
    duration_s: float,
    acceleration_limit: float,
) -> tuple[Trajectory, float]:
    """min ∫ supply power dt over [0, duration_s], rest to rest, by IPOPT from the positions
    ``guess`` (``(n + 1, 2)`` rad on the solver's grid); returns the solution sampled at 1 kHz, with
    one still sample before and after (so it lasts ``duration_s`` + 2 ms), and the solve's wall
    time. Raises ``RuntimeError`` where IPOPT does not converge."""
    import casadi as ca

    began = time.perf_counter()
    a = robot.actuator
    vmax = robot.limits.velocity_rad_s
    n = len(guess) - 1
    h = duration_s / n
    opti = ca.Opti()
    q = opti.variable(2, n + 1)
    v = opti.variable(2, n + 1)
    acc = opti.variable(2, n)
    m1, m2, l1, l2, g = robot.m1, robot.m2, robot.l1, robot.l2, robot.g
    jr = a.reflected_inertia
    nkt, eta = a.gear_ratio * a.torque_constant_nm_per_a, a.efficiency
    emf = a.back_emf_v_s_per_rad * a.gear_ratio
    vmax_winding = a.max_duty * a.supply_v
    energy: Any = 0
    for k in range(n):
        opti.subject_to(q[:, k + 1] == q[:, k] + h * v[:, k] + h * h / 2 * acc[:, k])
        opti.subject_to(v[:, k + 1] == v[:, k] + h * acc[:, k])
        qm = q[:, k] + h / 2 * v[:, k] + h * h / 8 * acc[:, k]
        vm = v[:, k] + h / 2 * acc[:, k]
        c2, s2 = ca.cos(qm[1]), ca.sin(qm[1])
        c1, c12 = ca.cos(qm[0]), ca.cos(qm[0] + qm[1])
        m11 = m1 * l1**2 + m2 * (l1**2 + l2**2 + 2 * l1 * l2 * c2) + jr
        m12 = m2 * (l2**2 + l1 * l2 * c2)
        m22 = m2 * l2**2 + jr
        hh = m2 * l1 * l2 * s2
        elbow = m2 * g * l2 * c12
        fr = [
            a.viscous_nm_s_per_rad * vm[j] + a.coulomb_nm * ca.tanh(vm[j] / COULOMB_SPEED) for j in range(2)
        ]
        tau = [
            m11 * acc[0, k] + m12 * acc[1, k] - hh * (2 * vm[0] * vm[1] + vm[1] ** 2)
            + (m1 + m2) * g * l1 * c1 + elbow + fr[0],
            m12 * acc[0, k] + m22 * acc[1, k] + hh * vm[0] ** 2 + elbow + fr[1],
        ]  # fmt: skip
        for j in range(2):
            # back-driven where τ·ω < 0: the sign of τ·tanh(ω/ε) smoothed over 0.2 mN·m
            back = 0.5 * (1 - ca.tanh(tau[j] * ca.tanh(vm[j] / GEARBOX_SPEED) / 2e-4))
            i = tau[j] / (nkt * (eta + (1 / eta - eta) * back))
            winding = a.resistance_ohm * i + emf * vm[j]
            opti.subject_to(opti.bounded(-vmax_winding, winding, vmax_winding))
            opti.subject_to(opti.bounded(-a.current_limit_a, i, a.current_limit_a))
            energy += h * (a.resistance_ohm * i**2 + emf * vm[j] * i)
    opti.minimize(energy)
    opti.subject_to(q[:, 0] == start)
    opti.subject_to(q[:, n] == goal)
    opti.subject_to(v[:, 0] == 0)
    opti.subject_to(v[:, n] == 0)
    opti.subject_to(opti.bounded(-vmax, v, vmax))
    opti.subject_to(opti.bounded(-acceleration_limit, acc, acceleration_limit))
    lim = robot.limits
    opti.subject_to(opti.bounded(math.radians(lim.theta1_deg[0]), q[0, :], math.radians(lim.theta1_deg[1])))
    opti.subject_to(opti.bounded(math.radians(lim.theta2_deg[0]), q[1, :], math.radians(lim.theta2_deg[1])))
    opti.set_initial(q, guess.T)
    opti.set_initial(v, np.gradient(guess, h, axis=0).T)
    opti.solver("ipopt", {"print_time": False}, {"print_level": 0, "sb": "yes", "max_iter": 1500})
    sol = opti.solve()
    wall = time.perf_counter() - began
    qs, vs, accs = (np.asarray(sol.value(x)) for x in (q, v, acc))
    rate = 1000.0
    t = np.arange(round(duration_s * rate) + 1) / rate
    k = np.minimum((t / h).astype(int), n - 1)
    dt = t - k * h
    pos = (qs[:, k] + vs[:, k] * dt + 0.5 * accs[:, k] * dt**2).T
    pos[-1] = goal
    pos = np.vstack([pos[:1], pos, pos[-1:]])
    # the limits hold on the solver's intervals exactly; the samples' differences straddle them
    traj = from_positions(
        pos, rate_hz=rate, velocity_limit=vmax * 1.001, acceleration_limit=acceleration_limit * 1.001
    )
    return traj, wall


def _min_jerk(x: np.ndarray) -> np.ndarray:
    return np.asarray(x**3 * (10 - 15 * x + 6 * x * x))


def guesses(
    robot: Robot,
    start: np.ndarray,
    goal: np.ndarray,
    default: Trajectory,
    slowed: Trajectory,
    n: int,
    duration: float,
) -> dict[str, np.ndarray]:
    """The solver's starts, as positions on its grid of ``n`` intervals over ``duration``."""
    t = np.linspace(0.0, duration, n + 1)

    def resample(traj: Trajectory) -> np.ndarray:
        return np.column_stack([np.interp(t, traj.t, traj.q[:, j], right=traj.q[-1, j]) for j in range(2)])

    out = {"the default": resample(default), "the straight line slowed": resample(slowed)}
    s = _min_jerk(t / duration)
    line = start + np.outer(s, goal - start)
    lo, hi = (math.radians(x) for x in robot.limits.theta2_deg)
    bump = np.sin(np.pi * s)
    for name, depth in (("an elbow dip below", -0.7), ("an elbow dip above", 0.7)):
        edge = min(start[1], goal[1]) if depth < 0 else max(start[1], goal[1])
        target = float(np.clip(edge + depth, lo + 0.05, hi - 0.05))
        mid = 0.5 * (start[1] + goal[1])
        if abs(target - mid) < 0.2:
            continue
        path = line.copy()
        path[:, 1] += (target - mid) * bump
        out[name] = path
    return out


def bench_move(
    robot: Robot,
    grid: Grid,
    costs: np.ndarray,
    start_deg: tuple[float, float],
    goal_deg: tuple[float, float],
    what: str,
    factor: float,
    cache: dict[str, Any] | None = None,
) -> Row:
    vmax = robot.limits.velocity_rad_s
    start, goal = grid.index_of(start_deg, "start"), grid.index_of(goal_deg, "goal")
    line = np.radians(plan(costs, grid, start, goal, LINEAR, velocity_limit_rad_s=vmax).path_deg)
    linear_s = path_duration_s(line, velocity_limit=vmax, acceleration_limit=ACCELERATION_LIMIT)
    deadline = None if factor == 1.0 else math.ceil(round(linear_s * factor * 1000, 6)) / 1000
    experiment = Experiment(plan_comparison(
        robot, grid, start, goal, [OPTIMAL, LINEAR], acceleration_limit=ACCELERATION_LIMIT,
        stream_rate=STREAM_RATE, deadline_s=deadline,
    ))  # fmt: skip
    deadline_s, window = experiment.deadline_s, experiment.window_s
    default = experiment.motions[0]
    assert default.optimal is not None
    planner_s = default.optimal.timings_ms["total"] / 1e3
    controller = VirtualController(robot)
    comparison = experiment.run(controller)
    measured = {s.method: s for s in comparison.summaries}
    predicted = {m.method: p.supply_j for m, p in zip(comparison.motions, comparison.predicted, strict=True)}

    duration = math.floor(round((deadline_s - 0.002) * 1000, 6)) / 1000  # the padding's 2 ms within it
    n = max(20, math.ceil(duration / INTERVAL_S))
    slowed = slowed_line(robot, line, duration, velocity_limit=vmax, acceleration_limit=ACCELERATION_LIMIT)
    fast = experiment.motions[1].trajectory
    p0, p1 = np.radians(np.array(start_deg, dtype=float)), np.radians(np.array(goal_deg, dtype=float))
    best: tuple[float, Trajectory, str] | None = None
    solve_s = 0.0
    key = f"{start_deg}->{goal_deg} x{factor:g} by {deadline_s:.3f} s"
    starts = guesses(robot, p0, p1, default.trajectory, slowed or fast, n, duration)
    if cache is not None and key in cache:  # the solves already done: stream their best again
        kept = cache[key]
        starts = {}
        traj = from_positions(
            np.array(kept["q"]), rate_hz=1000.0, velocity_limit=vmax * 1.001,
            acceleration_limit=ACCELERATION_LIMIT * 1.001,
        )  # fmt: skip
        best, solve_s = (window_energy(robot, traj, window).supply_j, traj, kept["from"]), kept["solve_s"]
    for name, guess in starts.items():
        try:
            traj, wall = collocate(
                robot, p0, p1, guess, duration_s=duration, acceleration_limit=ACCELERATION_LIMIT
            )
            check_trajectory(robot, traj)
        except (RuntimeError, HostError) as exc:
            print(f"  {what}: from {name}: no solution ({str(exc).splitlines()[0][:80]})", flush=True)
            continue
        solve_s += wall
        model_j = window_energy(robot, traj, window).supply_j
        print(f"  from {name}: {model_j:.5f} J (model) in {wall:.1f} s", flush=True)
        if best is None or model_j < best[0]:
            best = (model_j, traj, name)
    assert best is not None, "no start converged"
    model_j, reference, from_name = best
    if cache is not None:
        cache[key] = {"q": reference.q.tolist(), "from": from_name, "solve_s": solve_s}
    # the joints' friction fed forward, as the default's Experiment feeds it
    samples = controller.run_path(
        reference, method="reference", every=round(reference.rate_hz / STREAM_RATE), window_s=window,
        resistance_ohm=robot.actuator.resistance_ohm, feed_forward=lambda qd: friction(robot, qd),
    )  # fmt: skip
    ref = summarize(samples)
    ref_predicted = window_energy(robot, reference, window).supply_j
    lin, opt = measured[LINEAR], measured[OPTIMAL]
    followed = all(s.tracking_ok is not False for s in [*comparison.summaries, ref])
    straight = [m for m in (LINEAR, SLOWED) if m in measured]
    return Row(
        start_deg, goal_deg, what, deadline_s, window, lin.energy_j,
        measured[SLOWED].energy_j if SLOWED in measured else None,
        opt.energy_j, predicted[OPTIMAL], default.optimal.chosen, ref.energy_j, ref_predicted, model_j,
        from_name,
        opt.energy_j - ref.energy_j, 100 * (opt.energy_j - ref.energy_j) / lin.energy_j,
        100 * (predicted[OPTIMAL] - ref_predicted) / predicted[LINEAR], planner_s, solve_s,
        100 * (predicted[OPTIMAL] / opt.energy_j - 1), 100 * (ref_predicted / ref.energy_j - 1), followed,
        max((100 * (predicted[m] / measured[m].energy_j - 1) for m in straight), key=abs),
    )  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    parser.add_argument("--only", type=int, nargs="*", default=None, help="bench moves by number (from 0)")
    parser.add_argument("--json", metavar="FILE", default=None, help="also write the rows as JSON")
    parser.add_argument(
        "--cache", metavar="FILE", default=None,
        help="keep the reference's trajectories here; a move found in it streams them again, unsolved",
    )  # fmt: skip
    args = parser.parse_args()
    cache: dict[str, Any] | None = None
    if args.cache:
        try:
            with open(args.cache, encoding="utf-8") as f:
                cache = json.load(f)
        except FileNotFoundError:
            cache = {}
    robot = load_robot()
    grid = Grid.for_robot(robot)
    costs = power_map(robot, grid)
    chosen = range(len(MOVES)) if args.only is None else args.only
    rows: list[Row] = []
    began = time.perf_counter()
    for k in chosen:
        s, g, what, factor = MOVES[k]
        print(
            f"#{k} ({s[0]:g}°, {s[1]:g}°) → ({g[0]:g}°, {g[1]:g}°), {what}, deadline ×{factor:g}", flush=True
        )
        rows.append(bench_move(robot, grid, costs, s, g, what, factor, cache))
        if args.cache and cache is not None:
            with open(args.cache, "w", encoding="utf-8") as f:
                json.dump(cache, f)
        r = rows[-1]
        print(
            f"  linear {r.linear_j:.4f} J, default {r.default_j:.4f} J, reference {r.reference_j:.4f} J: "
            f"gap {r.gap_j * 1e3:+.1f} mJ, {r.gap_points:+.2f} points",
            flush=True,
        )
    print()
    where = f"{platform.node() or 'this machine'}, {os.cpu_count()} CPUs, Python {platform.python_version()}"
    print(
        f"{len(rows)} moves in {time.perf_counter() - began:.0f} s on {where}; supply energy on the rig (J)"
    )
    print(
        "| # | move | deadline, window | linear | linear slowed | default (chosen) | reference (from) "
        "| gap on the rig | in the model | planner | reference solves | prediction: default, reference |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for k, r in zip(chosen, rows, strict=True):
        slowed = "—" if r.slowed_j is None else f"{r.slowed_j:.4f}"
        print(
            f"| {k} | ({r.start[0]:g}°,{r.start[1]:g}°)→({r.goal[0]:g}°,{r.goal[1]:g}°) {r.what} "
            f"| {r.deadline_s:.3f} s, {r.window_s:.2f} s | {r.linear_j:.4f} | {slowed} "
            f"| {r.default_j:.4f} ({r.default_chosen}) | {r.reference_j:.4f} ({r.reference_start}) "
            f"| {r.gap_j * 1e3:+.1f} mJ, {r.gap_points:+.2f} pt | {r.model_gap_points:+.2f} pt "
            f"| {r.planner_s:.2f} s | {r.reference_s:.1f} s "
            f"| {r.default_prediction_pct:+.2f}%, {r.reference_prediction_pct:+.2f}% |"
        )
    gaps = [r.gap_points for r in rows]
    valid = [r.gap_points for r in rows if abs(r.reference_prediction_pct) <= 3.0]
    planner = [r.planner_s for r in rows]
    print()
    print(
        f"gap, points of saving: median {statistics.median(gaps):+.2f}, max {max(gaps):+.2f}; "
        f"within 0.5: {sum(g <= 0.5 for g in gaps)} of {len(gaps)}; where the rig measured the reference "
        f"within 3% of its prediction ({len(valid)} moves): max {max(valid, default=math.nan):+.2f}"
    )
    print(f"planner: median {statistics.median(planner):.2f} s, max {max(planner):.2f} s")
    worst = max(abs(x) for r in rows for x in (r.default_prediction_pct, r.reference_prediction_pct))
    straight = max(abs(r.straight_prediction_pct) for r in rows)
    followed = all(r.followed for r in rows)
    print(
        f"prediction against the analyzer: at worst {worst:.2f}% (default, reference), {straight:.2f}% "
        f"(the straight lines); every path followed: {followed}"
    )
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump([asdict(r) for r in rows], f, indent=1)
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
