"""Planning time and optimal energy of the energy-optimal motion, beside a general solver.

Ours: :func:`host.optimal.optimal_motion` (grid candidates, each timed by the phase-plane barrier
method of :mod:`host.timing`, the best refined). Anchor: the same optimal-control problem — path
and timing together, the same model, limits and arrival time — transcribed directly (joint
accelerations piecewise constant on a uniform time grid) and solved by IPOPT through CasADi, once
from the straight line as ``armhost run`` times it (a cold start) and once from our answer (how far
ours is from the optimum nearby). Every trajectory is scored by the same host model
(:func:`host.energy.window_energy`) over the same window. The import costs are measured in fresh
interpreters. Run side by side in one process::

    .venv/bin/python bench/bench_optimal.py [--start 0,0] [--goal 90,0] [--repeat 5]

Needs the ``bench`` extra (``pip install -e '.[bench]'``: CasADi, which bundles IPOPT).
"""

from __future__ import annotations

import argparse
import math
import statistics
import subprocess
import sys
import time

import numpy as np

from host.energy import window_energy
from host.grid import Grid
from host.optimal import optimal_motion
from host.powermap import power_map
from host.trajectory import Trajectory, from_path, from_positions
from protocol.robot import Robot, load_robot


def collocation(
    robot: Robot,
    start: np.ndarray,
    goal: np.ndarray,
    guess: Trajectory,
    *,
    duration_s: float,
    acceleration_limit: float,
    intervals: int = 100,
) -> tuple[Trajectory, float]:
    """The anchor: min ∫ supply power dt over path and timing, by IPOPT; returns the trajectory
    (sampled at 1 kHz) and the wall time (s), building the problem included."""
    import casadi as ca

    began = time.perf_counter()
    a = robot.actuator
    vmax = robot.limits.velocity_rad_s
    n, h = intervals, duration_s / intervals
    opti = ca.Opti()
    q = opti.variable(2, n + 1)
    v = opti.variable(2, n + 1)
    acc = opti.variable(2, n)
    m1, m2, l1, l2, g = robot.m1, robot.m2, robot.l1, robot.l2, robot.g
    jr = a.reflected_inertia
    nkt, eta = a.gear_ratio * a.torque_constant_nm_per_a, a.efficiency
    emf = a.back_emf_v_s_per_rad * a.gear_ratio
    energy = 0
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
        fr = [a.viscous_nm_s_per_rad * vm[j] + a.coulomb_nm * ca.tanh(vm[j] / 0.01) for j in range(2)]
        tau = [
            m11 * acc[0, k] + m12 * acc[1, k] - hh * (2 * vm[0] * vm[1] + vm[1] ** 2)
            + (m1 + m2) * g * l1 * c1 + elbow + fr[0],
            m12 * acc[0, k] + m22 * acc[1, k] + hh * vm[0] ** 2 + elbow + fr[1],
        ]  # fmt: skip
        for j in range(2):
            x = tau[j] * ca.tanh(vm[j] / 0.01)  # positive while the motor drives
            back = 0.5 * (1 - ca.tanh(x / 2e-4))  # 1 when back-driven: the host model's law, smoothed
            i = tau[j] / (nkt * (eta + (1 / eta - eta) * back))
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
    t_guess = np.linspace(0.0, guess.duration_s, n + 1)
    opti.set_initial(q, np.stack([np.interp(t_guess, guess.t, guess.q[:, j]) for j in range(2)]))
    opti.set_initial(v, np.stack([np.interp(t_guess, guess.t, guess.qd[:, j]) for j in range(2)]))
    opti.solver("ipopt", {"print_time": False}, {"print_level": 0, "sb": "yes", "max_iter": 1000})
    sol = opti.solve()
    wall = time.perf_counter() - began
    qs, vs, accs = sol.value(q), sol.value(v), sol.value(acc)
    rate = 1000.0  # the piecewise-constant accelerations sampled exactly at 1 kHz
    t = np.arange(round(duration_s * rate) + 1) / rate
    k = np.minimum((t / h).astype(int), n - 1)
    dt = t - k * h
    pos = (qs[:, k] + vs[:, k] * dt + 0.5 * accs[:, k] * dt**2).T
    pos = np.vstack([pos[:1], pos, pos[-1:]])
    # the limits hold at the nodes 10 ms apart, and between them up to sampling
    traj = from_positions(
        pos, rate_hz=rate, velocity_limit=vmax * 1.01, acceleration_limit=acceleration_limit * 1.2
    )
    return traj, wall


def import_s(code: str, repeat: int = 3) -> float:
    """Median wall time (s) of a fresh interpreter running ``code``, less one that does nothing
    (Python's own start, ~0.1 s here, is not counted)."""

    def run(source: str) -> float:
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", source], check=True)
        return time.perf_counter() - t0

    return statistics.median(run(code) - run("pass") for _ in range(repeat))


def main() -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    parser.add_argument("--start", default="0,0")
    parser.add_argument("--goal", default="90,0")
    parser.add_argument("--acceleration-limit", type=float, default=20.0)
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    robot = load_robot()
    grid = Grid.for_robot(robot)
    costs = power_map(robot, grid)
    s_deg = tuple(float(x) for x in args.start.split(","))
    g_deg = tuple(float(x) for x in args.goal.split(","))
    start, goal = grid.index_of(s_deg, "start"), grid.index_of(g_deg, "goal")
    amax = args.acceleration_limit
    runs = []
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        motion = optimal_motion(robot, grid, costs, start, goal, acceleration_limit=amax)
        runs.append(time.perf_counter() - t0)
    ours_s = statistics.median(runs)
    window = motion.window_s
    vmax = robot.limits.velocity_rad_s
    line = from_path(np.radians(np.array([s_deg, g_deg])), velocity_limit=vmax, acceleration_limit=amax)
    endpoints = (np.radians(s_deg), np.radians(g_deg))
    duration = motion.trajectory.duration_s
    rows = [("ours: " + motion.chosen, ours_s, motion.energy.supply_j)]
    for label, guess in (("from the straight line", line), ("from ours", motion.trajectory)):
        traj, wall = collocation(robot, *endpoints, guess, duration_s=duration, acceleration_limit=amax)
        rows.append((f"CasADi + IPOPT, {label}", wall, window_energy(robot, traj, window).supply_j))
    ours_import = import_s("import host.optimal")
    cold = import_s(
        "from protocol.robot import load_robot; from host.grid import Grid; "
        "from host.powermap import power_map; from host.optimal import optimal_motion; "
        "r = load_robot(); g = Grid.for_robot(r); "
        f"optimal_motion(r, g, power_map(r, g), g.index_of({s_deg}, 's'), g.index_of({g_deg}, 'g'), "
        f"acceleration_limit={amax})"
    )
    anchor_import = import_s(
        "import casadi as ca; x = ca.SX.sym('x'); "
        "ca.nlpsol('s', 'ipopt', {'x': x, 'f': x**2}, {'print_time': False, 'ipopt.print_level': 0})"
    )
    print(f"({args.start}) → ({args.goal}), acceleration ≤ {amax:g} rad/s², window {window:.2f} s")
    print(f"{'planner':<58}{'time':>9}{'energy':>11}{'vs linear':>11}")
    for label, wall, energy in rows:
        saving = 100 * (1 - energy / motion.baseline_j)
        print(f"{label[:57]:<58}{wall * 1e3:>7.0f}ms{energy:>9.5f} J{saving:>10.2f}%")
    base, best_line = motion.baseline_j, motion.linear_optimal_j
    print(f"linear as armhost run times it {base:.5f} J, optimally timed {best_line:.5f} J")
    print(f"time ratio, anchor from the straight line / ours: {rows[1][1] / ours_s:.1f}×")
    print(
        f"imports in a fresh interpreter: ours {ours_import * 1e3:.0f} ms, "
        f"CasADi + IPOPT {anchor_import * 1e3:.0f} ms"
    )
    print(f"cold start, fresh interpreter (imports, robot, power map, optimal motion): {cold * 1e3:.0f} ms")
    steps = ", ".join(f"{k} {v:.0f} ms" for k, v in motion.timings_ms.items())
    print(f"ours: median of {args.repeat} runs; the last: {steps}; {motion.newton_steps} Newton steps")


if __name__ == "__main__":
    main()
