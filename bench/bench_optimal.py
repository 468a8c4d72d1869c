"""Planning time and optimal energy of the energy-optimal motion, beside a general solver.

Ours: :func:`host.optimal.optimal_motion` (grid candidates, each timed by the phase-plane barrier
method, the best refined). Anchor: the same optimal-control problem — path and timing together —
transcribed directly (piecewise-constant joint accelerations on a uniform time grid, the motion
ending at the same time as ours) and solved by IPOPT through CasADi, from the straight line timed
as ``armhost run`` times it. Both trajectories are scored by the same host model
(:func:`host.energy.window_energy`) over the same window. Run side by side in one process::

    .venv/bin/python bench/bench_optimal.py [--start 0,0] [--goal 90,0] [--repeat 5]

Needs the ``bench`` extra (``pip install -e '.[bench]'``: CasADi, which bundles IPOPT).
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

import numpy as np

from host.energy import analyzer_window_s, window_energy
from host.grid import Grid
from host.optimal import optimal_motion
from host.powermap import power_map
from host.trajectory import Trajectory, from_path, from_positions
from protocol.robot import Robot, load_robot


def collocation(
    robot: Robot, start: np.ndarray, goal: np.ndarray, guess: Trajectory, *, duration_s: float,
    acceleration_limit: float, intervals: int = 100,
) -> tuple[Trajectory, float]:  # fmt: skip
    """The anchor: min ∫ supply power dt over path and timing, by IPOPT; returns the trajectory
    (sampled at 1 kHz) and the solver's wall time (s, building the problem included)."""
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
            back = 0.5 * (1 - ca.tanh(x / 2e-4))  # 1 when back-driven (the host model's law, smoothed)
            eff = eta + (1 / eta - eta) * back
            i = tau[j] / (nkt * eff)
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
    opti.solver("ipopt", {"print_time": False}, {"print_level": 0, "sb": "yes", "max_iter": 500})
    sol = opti.solve()
    wall = time.perf_counter() - began
    qs, vs, accs = sol.value(q), sol.value(v), sol.value(acc)
    # sample the piecewise-constant accelerations at 1 kHz, exactly
    rate = 1000.0
    t = np.arange(round(duration_s * rate) + 1) / rate
    k = np.minimum((t / h).astype(int), n - 1)
    tau = t - k * h
    pos = qs[:, k] + vs[:, k] * tau + 0.5 * accs[:, k] * tau**2
    pos = np.vstack([pos.T[:1], pos.T, pos.T[-1:]])
    traj = from_positions(
        pos, rate_hz=rate, velocity_limit=vmax * 1.01, acceleration_limit=acceleration_limit * 1.2
    )
    return traj, wall


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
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
    ours_s = []
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        motion = optimal_motion(robot, grid, costs, start, goal, acceleration_limit=args.acceleration_limit)
        ours_s.append(time.perf_counter() - t0)
    vmax = robot.limits.velocity_rad_s
    linear = from_path(
        np.radians([s_deg, g_deg]) if s_deg[1] == g_deg[1] else np.radians(np.array([s_deg, g_deg])),
        velocity_limit=vmax, acceleration_limit=args.acceleration_limit,
    )  # fmt: skip
    window = analyzer_window_s(motion.deadline_s)
    anchor, anchor_s = collocation(
        robot, np.radians(s_deg), np.radians(g_deg), linear, duration_s=motion.trajectory.duration_s,
        acceleration_limit=args.acceleration_limit,
    )  # fmt: skip
    e_anchor = window_energy(robot, anchor, window).supply_j
    ours = statistics.median(ours_s)
    print(
        f"({args.start}) → ({args.goal}), acceleration ≤ {args.acceleration_limit:g} rad/s², window {window:.2f} s"
    )
    print(f"{'planner':<44}{'time':>10}{'energy':>11}{'vs linear':>11}")
    print(
        f"{'ours: ' + motion.chosen:<44}{ours * 1e3:>8.0f}ms{motion.energy.supply_j:>9.5f} J"
        f"{100 * (1 - motion.energy.supply_j / motion.baseline_j):>10.2f}%"
    )
    print(
        f"{'anchor: CasADi + IPOPT, path and timing':<44}{anchor_s * 1e3:>8.0f}ms{e_anchor:>9.5f} J"
        f"{100 * (1 - e_anchor / motion.baseline_j):>10.2f}%"
    )
    print(
        f"linear as armhost run times it: {motion.baseline_j:.5f} J; optimally timed {motion.linear_optimal_j:.5f} J"
    )
    print(
        f"time ratio anchor / ours: {anchor_s / ours:.1f}×; ours (median of {args.repeat}): {motion.timings_ms}"
    )


if __name__ == "__main__":
    main()
