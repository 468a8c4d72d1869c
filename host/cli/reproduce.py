"""``armhost reproduce``: the paper's experiments, the paper's figure beside ours.

(a) eq. 12–13: the inertia + Coriolis share of ∫|τ|² on (0°,0°)→(45°,45°)→(90°,0°) at 2.1 rad/s
    (paper: 4%); (b) the energy saving of the energy-optimal path over the linear one in the full
    simulation at 2.1 rad/s (paper: 5%), at equal duration (the V-path of Fig. 8a, 90 moves, against
    the straight 90 moves) and at free duration (the exact optimum, 114 moves); (c) the pose-holding
    sweep of Fig. 3b against eq. 7's map. ``--figures DIR`` saves the map with the paths, the
    Cartesian end-effector paths of Fig. 9 and the power traces as PNG (needs matplotlib:
    ``pip install armsim[figures]``).
"""

from __future__ import annotations

import argparse
import json
import textwrap
from pathlib import Path
from typing import Any

import numpy as np

from host.cli.run import RunResult, run_paths
from host.errors import HostError
from host.grid import Grid
from host.trajectory import from_path
from protocol.robot import Robot, load_robot

__all__ = ["add_parser", "run"]

PAPER_SHARE_PCT = 4.0
PAPER_SAVING_PCT = 5.0


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    parser = sub.add_parser(
        "reproduce",
        help="run the paper's experiments and compare with its figures",
        description=__doc__.split("\n\n")[0] if __doc__ else None,
    )
    parser.add_argument("--robot", metavar="FILE", default=None, help="robot description TOML")
    parser.add_argument(
        "--acceleration-limit",
        type=float,
        default=20.0,
        metavar="RAD_S2",
        help="trajectory acceleration limit, rad/s² (default: 20)",
    )
    parser.add_argument(
        "--sweep-step",
        type=float,
        default=15.0,
        metavar="DEG",
        help="grid step of the pose sweep, degrees (default: 15)",
    )
    parser.add_argument("--figures", metavar="DIR", default=None, help="save the figures as PNG into DIR")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.set_defaults(func=run)


def inertia_share(robot: Robot, acceleration_limit: float, rotor_inertia: float = 0.0) -> dict[str, float]:
    """Eq. 12–13 on the V-path (0,0)→(45,45)→(90,0) at the velocity limit: E_ic / (E_ic + E_g)."""
    from firmware_sim.plant import ArmParameters, ArmPlant

    k = np.arange(91)
    path = np.radians(np.stack([k, np.where(k <= 45, k, 90 - k)], axis=1))
    traj = from_path(path, velocity_limit=robot.limits.velocity_rad_s, acceleration_limit=acceleration_limit)
    plant = ArmPlant(ArmParameters(robot.m1, robot.m2, robot.l1, robot.l2, robot.g, (rotor_inertia,) * 3))
    e_ic = e_g = 0.0
    dt = 1.0 / traj.rate_hz
    for q, qd, qdd in zip(traj.q, traj.qd, traj.qdd, strict=True):
        state_q, state_qd, state_qdd = (0.0, q[0], q[1]), (0.0, qd[0], qd[1]), (0.0, qdd[0], qdd[1])
        _, m11, m12, m22 = plant.mass_matrix(state_q)
        jr = rotor_inertia
        mq = ((m11 + jr) * state_qdd[1] + m12 * state_qdd[2], m12 * state_qdd[1] + (m22 + jr) * state_qdd[2])
        c = plant.coriolis(state_q, state_qd)
        g = plant.gravity(state_q)
        e_ic += (mq[0] ** 2 + mq[1] ** 2 + c[1] ** 2 + c[2] ** 2) * dt
        e_g += (g[1] ** 2 + g[2] ** 2) * dt
    return {
        "share_pct": 100 * e_ic / (e_ic + e_g),
        "e_inertia_coriolis": e_ic,
        "e_gravity": e_g,
        "duration_s": traj.duration_s,
    }


def torque_squared(robot: Robot, traj: Any) -> float:
    """∫|τ|² dt of the arm alone (M q̈ + C + G, θ0 at rest) along a trajectory, N²·m²·s."""
    from firmware_sim.plant import ArmParameters, ArmPlant

    plant = ArmPlant(ArmParameters(robot.m1, robot.m2, robot.l1, robot.l2, robot.g))
    total = 0.0
    for q, qd, qdd in zip(traj.q, traj.qd, traj.qdd, strict=True):
        tau = plant.inverse_dynamics((0.0, q[0], q[1]), (0.0, qd[0], qd[1]), (0.0, qdd[0], qdd[1]))
        total += tau[1] ** 2 + tau[2] ** 2
    return float(total / traj.rate_hz)


def savings(robot: Robot, acceleration_limit: float) -> tuple[RunResult, dict[str, Any]]:
    grid = Grid.for_robot(robot, "1")
    start, goal = grid.index_of(("0", "0"), "start"), grid.index_of(("90", "0"), "goal")
    result = run_paths(
        robot,
        grid,
        start,
        goal,
        ["equal-time", "exact", "linear"],
        acceleration_limit=acceleration_limit,
        stream_rate=100,
    )
    by = {s.method: s for s in result.summaries}
    lin = by["linear"]
    tau2 = {
        t_method: torque_squared(robot, traj)
        for t_method, traj in zip((p.method for p in result.plans), result.trajectories, strict=True)
    }
    out: dict[str, Any] = {}
    for method, label in (("equal-time", "equal_duration"), ("exact", "free_duration")):
        s = by[method]
        out[label] = {
            "torque_squared_saving_pct": 100 * (1 - tau2[method] / tau2["linear"]),
            "method": method,
            "duration_s": s.duration_s,
            "linear_duration_s": lin.duration_s,
            "supply_saving_pct": 100 * (1 - s.energy_j / lin.energy_j),
            "copper_saving_pct": 100 * (1 - s.copper_loss_j / lin.copper_loss_j),
            "energy_j": s.energy_j,
            "linear_energy_j": lin.energy_j,
            "copper_loss_j": s.copper_loss_j,
            "linear_copper_loss_j": lin.copper_loss_j,
        }
    return result, out


def sweep(robot: Robot, step: float) -> tuple[Any, dict[str, float]]:
    from firmware_sim.sweep import pose_sweep

    result = pose_sweep(robot, step)
    return result, {
        "correlation": result.correlation,
        "offset_w": result.offset_w,
        "slope_w_per_n2m2": result.slope_w_per_n2m2,
        "step_deg": step,
    }


def run(args: argparse.Namespace) -> int:
    robot = load_robot(args.robot)
    if not args.acceleration_limit > 0:
        raise ValueError("--acceleration-limit: must be positive")
    share = inertia_share(robot, args.acceleration_limit)
    share_rotor = inertia_share(robot, args.acceleration_limit, robot.actuator.reflected_inertia)
    share_by_accel = {a: inertia_share(robot, a)["share_pct"] for a in (10.0, 20.0, 50.0)}
    run_result, saving = savings(robot, args.acceleration_limit)
    sweep_result, fig3 = sweep(robot, args.sweep_step)
    doc = {
        "acceleration_limit_rad_s2": args.acceleration_limit,
        "velocity_limit_rad_s": robot.limits.velocity_rad_s,
        "a_inertia_coriolis_share": {
            "paper_pct": PAPER_SHARE_PCT,
            **share,
            "with_rotor_inertia_pct": share_rotor["share_pct"],
            "by_acceleration_limit_pct": share_by_accel,
        },
        "b_energy_saving": {"paper_pct": PAPER_SAVING_PCT, **saving},
        "c_pose_sweep": {"paper": "measured map resembles eq. 7, with noise and an offset", **fig3},
    }
    if args.figures:
        doc["figures"] = save_figures(Path(args.figures), robot, run_result, sweep_result)
    if args.json:
        print(json.dumps(doc))
    else:
        print(render(doc))
    return 0


def render(doc: dict[str, Any]) -> str:
    a, b, c = doc["a_inertia_coriolis_share"], doc["b_energy_saving"], doc["c_pose_sweep"]
    eq, free = b["equal_duration"], b["free_duration"]
    by = ", ".join(f"{v:.1f}% at {k:g}" for k, v in a["by_acceleration_limit_pct"].items())
    rotor = a["with_rotor_inertia_pct"]
    longer = 100 * (free["duration_s"] / free["linear_duration_s"] - 1)
    sweep_label = f"(c) pose sweep vs eq. 7 (Fig. 3), {c['step_deg']:g}° grid"
    lines = [
        f"The paper's experiments at {doc['velocity_limit_rad_s']:g} rad/s, acceleration limit "
        f"{doc['acceleration_limit_rad_s2']:g} rad/s²",
        "",
        f"{'experiment':<58}{'paper':>8}  ours",
        f"{'(a) inertia + Coriolis share of ∫|τ|², (0,0)→(45,45)→(90,0)':<58}{'4%':>8}  "
        f"{a['share_pct']:.1f}% (arm alone; {rotor:.1f}% with the motors' rotor inertia)",
        f"{'':<58}{'':>8}  by acceleration limit (rad/s²): {by}",
        f"{'(b) saving against linear, equal duration (V-path, 90 moves)':<58}{'5%':>8}  "
        f"{eq['supply_saving_pct']:.1f}% of supply energy, {eq['copper_saving_pct']:.1f}% of copper loss "
        f"({eq['duration_s']:.2f} s vs {eq['linear_duration_s']:.2f} s)",
        f"{'    saving against linear, free duration (exact, 114 moves)':<58}{'—':>8}  "
        f"{free['supply_saving_pct']:.1f}% of supply energy, {free['copper_saving_pct']:.1f}% of copper loss "
        f"({free['duration_s']:.2f} s vs {free['linear_duration_s']:.2f} s)",
        f"{'    ∫|τ|² of the arm along the trajectories (model)':<58}{'—':>8}  "
        f"equal duration {eq['torque_squared_saving_pct']:.1f}%, free duration "
        f"{free['torque_squared_saving_pct']:.1f}%",
        f"{sweep_label:<58}{'similar':>8}  r = {c['correlation']:.5f}, offset {c['offset_w']:.3f} W, "
        f"slope {c['slope_w_per_n2m2']:.1f} W per N²m²",
        "",
        "Where ours differ, and why:",
    ]
    notes = [
        f"(a) The share depends on the acceleration profile, which the paper does not state: "
        f"{a['share_pct']:.1f}% at {doc['acceleration_limit_rad_s2']:g} rad/s² ({by}). The geared motors' "
        f"rotor inertia, which the paper's model lacks, raises it to {rotor:.1f}%.",
        f"(b) The copper loss, the quantity the power map models, falls by {eq['copper_saving_pct']:.1f}% at "
        f"equal duration; the supply energy only by {eq['supply_saving_pct']:.1f}%, because it also pays the "
        "board's constant draw and the motors' back-EMF work, which the map ignores. The exact optimum takes "
        f"{longer:.0f}% longer: its copper loss falls by {free['copper_saving_pct']:.1f}%, but its supply "
        f"energy changes by {-free['supply_saving_pct']:+.1f}%, since the board draws for longer. "
        "The paper's 5% does not say which energy, over which window, with which motor and board; "
        "ours are stated here. The arm's "
        f"∫|τ|² along our trajectories falls by {eq['torque_squared_saving_pct']:.1f}% (equal duration): "
        "it depends on the timing law (ours: the same FIR smoothing for every path).",
        f"(c) The simulated sweep has no mechanical noise, so r = {c['correlation']:.5f}; the offset, "
        f"{c['offset_w']:.3f} W, is the board's draw (the paper's measured map showed an offset too).",
    ]
    lines += [textwrap.fill(n, width=100, initial_indent="- ", subsequent_indent="  ") for n in notes]
    if "figures" in doc:
        lines.append("figures: " + ", ".join(doc["figures"]))
    return "\n".join(lines)


def save_figures(directory: Path, robot: Robot, result: RunResult, sweep_result: Any) -> list[str]:
    """The map with the paths, Fig. 9's Cartesian paths and the power traces, as PNG."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as exc:
        raise HostError("--figures needs matplotlib: pip install 'armsim[figures]'") from exc
    directory.mkdir(parents=True, exist_ok=True)
    written = []
    grid = result.grid
    colours = {"equal-time": "tab:red", "exact": "tab:orange", "linear": "tab:cyan"}

    fig, ax = plt.subplots(figsize=(7, 4.2), dpi=110)
    extent = (
        float(grid.theta2_deg()[0]),
        float(grid.theta2_deg()[-1]),
        float(grid.theta1_deg()[0]),
        float(grid.theta1_deg()[-1]),
    )
    image = ax.imshow(
        result.costs / result.costs.max(), origin="lower", extent=extent, aspect="auto", cmap="viridis"
    )
    for p, t in zip(result.plans, result.trajectories, strict=True):
        ax.plot(p.path_deg[:, 1], p.path_deg[:, 0], color=colours.get(p.method, "w"), lw=1.2, ls="--")
        ax.plot(
            np.degrees(t.q[:, 1]),
            np.degrees(t.q[:, 0]),
            color=colours.get(p.method, "w"),
            lw=2,
            label=f"{p.method} ({p.moves} moves)",
        )
    ax.set_xlabel("θ2 (°)")
    ax.set_ylabel("θ1 (°)")
    ax.set_xlim(-60, 90)
    ax.set_ylim(0, 100)
    ax.set_title("Gravity power map W (per unit), grid paths (dashed) and trajectories")
    fig.colorbar(image, ax=ax, label="W / W_max")
    ax.legend(loc="upper right", fontsize=8)
    written.append(_save(fig, directory / "map_paths.png"))

    fig, ax = plt.subplots(figsize=(5, 4.2), dpi=110)
    for t, p in zip(result.trajectories, result.plans, strict=True):
        x = robot.l1 * np.cos(t.q[:, 0]) + robot.l2 * np.cos(t.q[:, 0] + t.q[:, 1])
        y = robot.l1 * np.sin(t.q[:, 0]) + robot.l2 * np.sin(t.q[:, 0] + t.q[:, 1])
        ax.plot(x * 1000, y * 1000, color=colours.get(p.method, "k"), lw=2, label=p.method)
    ax.set_aspect("equal")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_title("End-effector paths in Cartesian space (Fig. 9)")
    ax.legend(fontsize=8)
    written.append(_save(fig, directory / "cartesian_paths.png"))

    fig, ax = plt.subplots(figsize=(7, 3.4), dpi=110)
    for s in result.samples:
        when = (s.reading_tick - s.start_tick) / s.rate_hz
        ax.step(when, s.reading_power, where="post", color=colours.get(s.method, "k"), label=s.method)
    ax.set_xlabel("time from stream start (s)")
    ax.set_ylabel("supply power (W), analyzer, 50 ms")
    ax.set_xlim(-0.1, 1.6)
    ax.set_title("Supply power during the move")
    ax.legend(fontsize=8)
    written.append(_save(fig, directory / "power_traces.png"))

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4), dpi=110)
    ext = (
        float(sweep_result.theta2_deg[0]),
        float(sweep_result.theta2_deg[-1]),
        float(sweep_result.theta1_deg[0]),
        float(sweep_result.theta1_deg[-1]),
    )
    axes[0].imshow(sweep_result.model / sweep_result.model.max(), origin="lower", extent=ext, aspect="auto")
    axes[0].set_title("eq. 7 map (Fig. 3a), per unit")
    axes[1].imshow(sweep_result.measured_w, origin="lower", extent=ext, aspect="auto")
    axes[1].set_title(f"measured supply power (Fig. 3b), r = {sweep_result.correlation:.4f}")
    for a in axes:
        a.set_xlabel("θ2 (°)")
        a.set_ylabel("θ1 (°)")
    written.append(_save(fig, directory / "pose_sweep.png"))
    return written


def _save(fig: Any, path: Path) -> str:
    fig.tight_layout()
    fig.savefig(path)
    import matplotlib.pyplot as plt

    plt.close(fig)
    return str(path)
