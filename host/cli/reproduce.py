"""``armhost reproduce``: the paper's experiments, the paper's figure beside ours.

(a) eq. 12–13: the inertia + Coriolis share of ∫|τ|² on (0°,0°)→(45°,45°)→(90°,0°) at the velocity
    limit (paper: 4%); (b) the energy saving of the energy-optimal path over the linear one in the
    full simulation at the velocity limit (paper: 5%), at equal duration (the V-path of Fig. 8a, with
    as many moves as the straight path) and at free duration (the exact optimum, however many moves
    it takes); (c) the pose-holding sweep of Fig. 3b against eq. 7's map. ``--figures DIR`` saves the
    map with the paths, the Cartesian end-effector paths of Fig. 9 and the power traces as PNG (needs
    matplotlib: ``pip install armsim[figures]``).
"""

from __future__ import annotations

import argparse
import json
import textwrap
from pathlib import Path
from typing import Any

import numpy as np

from host.cli.common import writable_path
from host.cli.run import RunResult, run_paths
from host.errors import GridError, HostError
from host.grid import Grid
from host.trajectory import MAX_RAMP_S, check_limits, from_path
from protocol.robot import Robot, load_robot

__all__ = ["add_parser", "run"]

PAPER_SHARE_PCT = 4.0
PAPER_SAVING_PCT = 5.0
FIGURES = ("map_paths.png", "cartesian_paths.png", "power_traces.png", "pose_sweep.png")
FIGURE_MARGIN = 0.1  # the figures' axes: the data's range and this fraction of it on either side


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    parser = sub.add_parser(
        "reproduce",
        help="run the paper's experiments and compare with its figures",
        description=__doc__.split("\n\n")[0].replace("``", "") if __doc__ else None,
    )
    parser.add_argument("--robot", metavar="FILE", default=None, help="robot description TOML")
    parser.add_argument(
        "--acceleration-limit",
        type=float,
        default=20.0,
        metavar="RAD_S2",
        help="trajectory acceleration limit, rad/s² (default: 20); at least the velocity limit over "
        f"{MAX_RAMP_S:g} s",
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
    moves = {p.method: p.moves for p in result.plans}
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
            "moves": moves[method],
            "linear_moves": moves["linear"],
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
    from host.sweep import pose_sweep

    result = pose_sweep(robot, step)
    return result, {
        "correlation": result.correlation,
        "offset_w": result.offset_w,
        "slope_w_per_n2m2": result.slope_w_per_n2m2,
        "step_deg": step,
    }


def run(args: argparse.Namespace) -> int:
    robot = load_robot(args.robot)
    check_limits(robot.limits.velocity_rad_s, args.acceleration_limit, what="--acceleration-limit")
    try:
        Grid.for_robot(robot, str(args.sweep_step))
    except GridError as exc:
        raise GridError(f"--sweep-step: {str(exc).removeprefix('step: ')}") from None
    if args.figures:  # before the experiments: a bad directory must not cost them
        writable_path(args.figures, "--figures", directory=True)
        _pyplot()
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
        doc["figures"] = [str(Path(args.figures) / name) for name in FIGURES]
    # the results first: if the figures cannot be saved after all, nothing computed is lost
    print(json.dumps(doc) if args.json else render(doc), flush=True)
    if args.figures:
        written = save_figures(Path(args.figures), robot, run_result, sweep_result)
        if not args.json:
            print("figures: " + ", ".join(written))
    return 0


def _change(saving_pct: float) -> str:
    """How a quantity changed, given its saving in percent: "falls by 10.4%", "rises by 6.2%"."""
    if round(saving_pct, 1) == 0:
        return "does not change"
    return f"{'falls' if saving_pct > 0 else 'rises'} by {abs(saving_pct):.1f}%"


def render(doc: dict[str, Any]) -> str:
    a, b, c = doc["a_inertia_coriolis_share"], doc["b_energy_saving"], doc["c_pose_sweep"]
    eq, free = b["equal_duration"], b["free_duration"]
    by = ", ".join(f"{v:.1f}% at {float(k):g}" for k, v in a["by_acceleration_limit_pct"].items())
    rotor = a["with_rotor_inertia_pct"]
    if round(rotor, 1) == round(a["share_pct"], 1):
        rotor_text = f"leaves it at {rotor:.1f}%"
    else:
        rotor_text = f"{'raises' if rotor > a['share_pct'] else 'lowers'} it to {rotor:.1f}%"
    longer = 100 * (free["duration_s"] / free["linear_duration_s"] - 1)
    # (b)'s explanation, worded by the signs of the figures (a heavier arm or another motor can flip them)
    copper_eq, supply_eq = eq["copper_saving_pct"], eq["supply_saving_pct"]
    if 0 < supply_eq < copper_eq:
        supply_eq_text = f"the supply energy only by {supply_eq:.1f}%, because it"
    else:
        supply_eq_text = f"the supply energy {_change(supply_eq)}: it"
    copper_free, supply_free = free["copper_saving_pct"], free["supply_saving_pct"]
    if free["duration_s"] > free["linear_duration_s"]:
        free_time = f"takes {longer:.0f}% longer"
        reason = f", {'since' if supply_free < 0 else 'although'} the board draws for longer"
    else:
        free_time, reason = "takes no longer than the linear path", ""
    conjunction = "but" if (copper_free > 0) != (supply_free > 0) else "and"
    equal_label = f"(b) saving against linear, equal duration (V-path, {eq['moves']} moves)"
    free_label = f"    saving against linear, free duration ({free['method']}, {free['moves']} moves)"
    sweep_label = f"(c) pose sweep vs eq. 7 (Fig. 3), {c['step_deg']:g}° grid"
    lines = [
        f"The paper's experiments at {doc['velocity_limit_rad_s']:g} rad/s, acceleration limit "
        f"{doc['acceleration_limit_rad_s2']:g} rad/s²",
        "",
        f"{'experiment':<58}{'paper':>8}  ours",
        f"{'(a) inertia + Coriolis share of ∫|τ|², (0,0)→(45,45)→(90,0)':<58}{a['paper_pct']:>7g}%  "
        f"{a['share_pct']:.1f}% (arm alone; {rotor:.1f}% with the motors' rotor inertia)",
        f"{'':<58}{'':>8}  by acceleration limit (rad/s²): {by}",
        f"{equal_label:<58}{b['paper_pct']:>7g}%  "
        f"{eq['supply_saving_pct']:.1f}% of supply energy, {eq['copper_saving_pct']:.1f}% of copper loss "
        f"({eq['duration_s']:.2f} s vs {eq['linear_duration_s']:.2f} s)",
        f"{free_label:<58}{'—':>8}  "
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
        f"rotor inertia, which the paper's model lacks, {rotor_text}.",
        f"(b) The copper loss, the quantity the power map models, {_change(copper_eq)} at equal duration; "
        f"{supply_eq_text} also pays the board's constant draw and the motors' back-EMF work, which the map "
        f"ignores. The exact optimum {free_time}: its copper loss {_change(copper_free)}, {conjunction} its "
        f"supply energy changes by {-supply_free:+.1f}%{reason}. "
        f"The paper's {b['paper_pct']:g}% does not say which energy, over which window, with which motor and "
        "board; ours are stated here. The arm's "
        f"∫|τ|² along our trajectories {_change(eq['torque_squared_saving_pct'])} (equal duration): "
        "it depends on the timing law (ours: the same FIR smoothing for every path).",
        f"(c) The simulated sweep has no mechanical noise, so r = {c['correlation']:.5f}; the offset, "
        f"{c['offset_w']:.3f} W, is the board's draw (the paper's measured map showed an offset too).",
    ]
    lines += [textwrap.fill(n, width=100, initial_indent="- ", subsequent_indent="  ") for n in notes]
    return "\n".join(lines)


def save_figures(directory: Path, robot: Robot, result: RunResult, sweep_result: Any) -> list[str]:
    """The map with the paths, Fig. 9's Cartesian paths, the power traces and the sweep, as PNG
    (:data:`FIGURES`, in that order); the axes span the data."""
    plt = _pyplot()
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise HostError(f"--figures: cannot create {directory}: {exc.strerror or exc}") from exc
    names = iter(FIGURES)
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
    theta = np.vstack([p.path_deg for p in result.plans] + [np.degrees(t.q) for t in result.trajectories])
    pad = FIGURE_MARGIN * float(np.max(np.ptp(theta, axis=0))) or grid.step_deg
    ax.set_xlim(max(extent[0], theta[:, 1].min() - pad), min(extent[1], theta[:, 1].max() + pad))
    ax.set_ylim(max(extent[2], theta[:, 0].min() - pad), min(extent[3], theta[:, 0].max() + pad))
    ax.set_title("Gravity power map W (per unit), grid paths (dashed) and trajectories")
    fig.colorbar(image, ax=ax, label="W / W_max")
    ax.legend(loc="best", fontsize=8)
    written.append(_save(fig, directory / next(names)))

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
    written.append(_save(fig, directory / next(names)))

    fig, ax = plt.subplots(figsize=(7, 3.4), dpi=110)
    for s in result.samples:
        when = (s.reading_tick - s.start_tick) / s.rate_hz
        ax.step(when, s.reading_power, where="post", color=colours.get(s.method, "k"), label=s.method)
    ax.set_xlabel("time from stream start (s)")
    ax.set_ylabel("supply power (W), analyzer, 50 ms")
    window_s = max((s.window_end_tick - s.start_tick) / s.rate_hz for s in result.samples)
    ax.set_xlim(-FIGURE_MARGIN * window_s, (1 + FIGURE_MARGIN) * window_s)
    ax.set_title("Supply power during the move")
    ax.legend(fontsize=8)
    written.append(_save(fig, directory / next(names)))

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
    written.append(_save(fig, directory / next(names)))
    return written


def _pyplot() -> Any:
    """matplotlib's pyplot on the Agg backend; a :class:`HostError` if matplotlib is missing."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as exc:
        raise HostError("--figures needs matplotlib: pip install 'armsim[figures]'") from exc
    return plt


def _save(fig: Any, path: Path) -> str:
    fig.tight_layout()
    try:
        fig.savefig(path)
    except OSError as exc:
        raise HostError(f"--figures: cannot write {path}: {exc.strerror or exc}") from exc
    finally:
        _pyplot().close(fig)
    return str(path)
