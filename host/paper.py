"""The paper's experiments, run on this project's rig, beside the paper's figures.

(a) eq. 12–13: the inertia + Coriolis share of ∫|τ|² on (0°,0°)→(45°,45°)→(90°,0°) at the velocity
    limit (paper: 4%); (b) the energy saving of the energy-optimal path over the linear one in the
    full simulation at the velocity limit (paper: 5%), at equal duration (the V-path of Fig. 8a, with
    as many moves as the straight path) and at free duration (the exact optimum, however many moves
    it takes), each pair measured over one window; (c) the pose-holding sweep of Fig. 3b against
    eq. 7's map. :func:`reproduce` runs them; :func:`render` says where ours differ, and why.
"""

from __future__ import annotations

import dataclasses
import textwrap
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from host.devices import VirtualController
from host.experiment import Comparison, Experiment, plan_comparison
from host.grid import Grid
from host.sweep import SweepResult
from host.trajectory import check_limits, from_path
from protocol.arm import ArmDynamics, ArmParameters
from protocol.robot import Robot

__all__ = ["Reproduction", "inertia_share", "render", "reproduce", "torque_squared"]

PAPER_SHARE_PCT = 4.0
PAPER_SAVING_PCT = 5.0


def inertia_share(robot: Robot, acceleration_limit: float, rotor_inertia: float = 0.0) -> dict[str, float]:
    """Eq. 12–13 on the V-path (0,0)→(45,45)→(90,0) at the velocity limit: E_ic / (E_ic + E_g)."""
    k = np.arange(91)
    path = np.radians(np.stack([k, np.where(k <= 45, k, 90 - k)], axis=1))
    traj = from_path(path, velocity_limit=robot.limits.velocity_rad_s, acceleration_limit=acceleration_limit)
    arm = ArmParameters.of(robot, arm_only=True)
    plant = ArmDynamics(dataclasses.replace(arm, rotor_inertia=(rotor_inertia,) * 3))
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
    plant = ArmDynamics(ArmParameters.of(robot, arm_only=True))
    total = 0.0
    for q, qd, qdd in zip(traj.q, traj.qd, traj.qdd, strict=True):
        tau = plant.inverse_dynamics((0.0, q[0], q[1]), (0.0, qd[0], qd[1]), (0.0, qdd[0], qdd[1]))
        total += tau[1] ** 2 + tau[2] ** 2
    return float(total / traj.rate_hz)


def savings(robot: Robot, acceleration_limit: float) -> tuple[list[Comparison], dict[str, Any]]:
    """(b) on the rig, each set of motions measured over one window: at the straight path's deadline
    the V-path (the paper's Fig. 8a) and the energy-optimal motion against linear; at the paper's
    exact path's own (longer) duration the exact path and the energy-optimal motion against linear;
    and how far the paper's method is from the optimum, split into what its timing costs (its path
    timed for the least energy, by the model) and what its geometry does."""
    from host.optimal import time_optimally

    grid = Grid.for_robot(robot, "1")
    start, goal = grid.index_of(("0", "0"), "start"), grid.index_of(("90", "0"), "goal")

    def compare(methods: list[str], deadline_s: float | None) -> Comparison:
        experiment = Experiment(
            plan_comparison(
                robot,
                grid,
                start,
                goal,
                methods,
                acceleration_limit=acceleration_limit,
                deadline_s=deadline_s,
            )
        )
        with VirtualController(robot) as controller:
            return experiment.run(controller)

    equal = compare(["equal-time", "optimal", "linear"], None)
    exact = plan_comparison(robot, grid, start, goal, ["exact"], acceleration_limit=acceleration_limit)
    free = compare(["exact", "optimal", "linear"], exact.motions[0].trajectory.duration_s)
    out: dict[str, Any] = {}
    for comparison, label in ((equal, "equal_duration"), (free, "free_duration")):
        by = {
            s.method: (s, m, p)
            for s, m, p in zip(comparison.summaries, comparison.motions, comparison.predicted, strict=True)
        }
        main, motion, _ = by[comparison.methods[0]]
        opt, opt_motion, opt_predicted = by["optimal"]
        lin, lin_motion, _ = by["linear"]
        out[label] = {
            "torque_squared_saving_pct": 100
            * (1 - torque_squared(robot, motion.trajectory) / torque_squared(robot, lin_motion.trajectory)),
            "method": main.method,
            "moves": motion.moves,
            "linear_moves": lin_motion.moves,
            "duration_s": main.duration_s,
            "linear_duration_s": lin.duration_s,
            "deadline_s": comparison.deadline_s,
            "window_s": main.window_s,
            "supply_saving_pct": 100 * (1 - main.energy_j / lin.energy_j),
            "copper_saving_pct": 100 * (1 - main.copper_loss_j / lin.copper_loss_j),
            "energy_j": main.energy_j,
            "linear_energy_j": lin.energy_j,
            "copper_loss_j": main.copper_loss_j,
            "linear_copper_loss_j": lin.copper_loss_j,
            "optimal": {
                "energy_j": opt.energy_j,
                "predicted_energy_j": opt_predicted.supply_j,
                "duration_s": opt.duration_s,
                "supply_saving_pct": 100 * (1 - opt.energy_j / lin.energy_j),
                "copper_saving_pct": 100 * (1 - opt.copper_loss_j / lin.copper_loss_j),
                "chosen": opt_motion.optimal.chosen if opt_motion.optimal is not None else None,
            },
        }
    # the paper's method against the optimum, at its own deadline: timing vs geometry (the model's
    # figures, which the rig confirms for these motions to a few tenths of a percent)
    paper_summary, paper_motion, paper_predicted = free.summaries[0], free.motions[0], free.predicted[0]
    opt_predicted = free.predicted[1]
    timed = time_optimally(
        robot,
        paper_motion.trajectory,
        acceleration_limit=acceleration_limit,
        deadline_s=free.deadline_s,
        window_s=free.window_s,
    )
    above = paper_predicted.supply_j - opt_predicted.supply_j
    timing = paper_predicted.supply_j - timed.energy.supply_j
    out["paper_gap"] = {
        "method": paper_summary.method,
        "deadline_s": free.deadline_s,
        "window_s": free.window_s,
        "paper_j": paper_predicted.supply_j,
        "paper_timed_optimally_j": timed.energy.supply_j,
        "paper_timed_optimally_duration_s": timed.trajectory.duration_s,
        "optimal_j": opt_predicted.supply_j,
        "above_optimum_pct": 100 * above / opt_predicted.supply_j,
        "timing_pct": 100 * timing / opt_predicted.supply_j,
        "geometry_pct": 100 * (above - timing) / opt_predicted.supply_j,
    }
    return [equal, free], out


def sweep(
    robot: Robot, step: float, progress: Callable[[float], None] | None = None
) -> tuple[SweepResult, dict[str, float]]:
    from host.sweep import pose_sweep

    result = pose_sweep(robot, step, progress=progress)
    return result, {
        "correlation": result.correlation,
        "offset_w": result.offset_w,
        "slope_w_per_n2m2": result.slope_w_per_n2m2,
        "step_deg": step,
    }


@dataclass
class Reproduction:
    """The experiments' figures (``doc``, what ``--json`` prints) and the runs behind them."""

    doc: dict[str, Any]
    comparisons: list[Comparison]
    sweep: SweepResult


def reproduce(
    robot: Robot,
    acceleration_limit: float,
    sweep_step: float,
    progress: Callable[[float], None] | None = None,
) -> Reproduction:
    """Run (a), (b) and (c); ``progress`` hears the pose sweep's fraction done (its longest part)."""
    check_limits(robot.limits.velocity_rad_s, acceleration_limit)
    share = inertia_share(robot, acceleration_limit)
    share_rotor = inertia_share(robot, acceleration_limit, robot.actuator.reflected_inertia)
    share_by_accel = {a: inertia_share(robot, a)["share_pct"] for a in (10.0, 20.0, 50.0)}
    comparisons, saving = savings(robot, acceleration_limit)
    sweep_result, fig3 = sweep(robot, sweep_step, progress)
    doc = {
        "acceleration_limit_rad_s2": acceleration_limit,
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
    return Reproduction(doc, comparisons, sweep_result)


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
        free_time = (
            f"takes {longer:.0f}% longer, so it cannot arrive by the straight path's "
            f"{free['linear_duration_s']:.2f} s; measured with it over one window of "
            f"{free['window_s']:.2f} s (its own duration plus settling, the straight path holding at the "
            "goal meanwhile)"
        )
    else:
        free_time = (
            f"takes no longer than the linear path; measured with it over one {free['window_s']:.2f} s window"
        )
    conjunction = "but" if (copper_free > 0) != (supply_free > 0) else "and"
    equal_label = f"(b) saving against linear, equal duration (V-path, {eq['moves']} moves)"
    free_label = f"    saving against linear, free duration ({free['method']}, {free['moves']} moves)"
    sweep_label = f"(c) pose sweep vs eq. 7 (Fig. 3), {c['step_deg']:g}° grid"
    optimal_eq_label = "    energy-optimal motion, by the V-path's deadline"
    optimal_free_label = f"    energy-optimal motion, by the {free['method']} path's deadline"
    gap = b["paper_gap"]
    gap_label = f"    the paper's method ({gap['method']}) above the optimum"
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
        f"{optimal_eq_label:<58}{'—':>8}  "
        f"{eq['optimal']['supply_saving_pct']:.1f}% of supply energy, "
        f"{eq['optimal']['copper_saving_pct']:.1f}% of copper loss ({eq['optimal']['duration_s']:.2f} s vs "
        f"{eq['linear_duration_s']:.2f} s, window {eq['window_s']:.2f} s)",
        f"{free_label:<58}{'—':>8}  "
        f"{free['supply_saving_pct']:.1f}% of supply energy, {free['copper_saving_pct']:.1f}% of copper loss "
        f"({free['duration_s']:.2f} s vs {free['linear_duration_s']:.2f} s)",
        f"{optimal_free_label:<58}{'—':>8}  "
        f"{free['optimal']['supply_saving_pct']:.1f}% of supply energy, "
        f"{free['optimal']['copper_saving_pct']:.1f}% of copper loss "
        f"({free['optimal']['duration_s']:.2f} s vs "
        f"{free['linear_duration_s']:.2f} s, window {free['window_s']:.2f} s)",
        f"{gap_label:<58}{'—':>8}  "
        f"{gap['above_optimum_pct']:.1f}% more supply energy: {gap['timing_pct']:.1f} points its timing, "
        f"{gap['geometry_pct']:.1f} its path (model)",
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
        f"supply energy {_change(supply_free)}. "
        f"The paper's {b['paper_pct']:g}% does not say which energy, over which window, with which motor and "
        "board; ours are stated here. The arm's "
        f"∫|τ|² along our trajectories {_change(eq['torque_squared_saving_pct'])} (equal duration): "
        "it depends on the timing law (ours: the same FIR smoothing for every path).",
        f"(b) The energy-optimal motion saves {eq['optimal']['supply_saving_pct']:.1f}% of the supply energy "
        f"at the straight path's deadline, "
        f"{eq['optimal']['supply_saving_pct'] - eq['supply_saving_pct']:.1f} "
        f"points more than the V-path: most of the paper's 'future work' is timing. At the exact path's own "
        f"{gap['deadline_s']:.2f} s the paper's method spends {gap['above_optimum_pct']:.1f}% more than the "
        f"optimum: {gap['timing_pct']:.1f} points of that are its timing (every move at the velocity limit; "
        f"the same path timed for the least energy spends {gap['paper_timed_optimally_j']:.4f} J) and "
        f"{gap['geometry_pct']:.1f} its path's geometry. Given {gap['deadline_s']:.2f} s the optimum arrives "
        f"after {free['optimal']['duration_s']:.2f} s and saves about the same joules as by "
        f"{eq['optimal']['duration_s']:.2f} s; over the longer window (the board's draw) they are a smaller "
        "share.",
        f"(c) The simulated sweep has no mechanical noise, so r = {c['correlation']:.5f}; the offset, "
        f"{c['offset_w']:.3f} W, is the board's draw (the paper's measured map showed an offset too).",
    ]
    lines += [textwrap.fill(n, width=100, initial_indent="- ", subsequent_indent="  ") for n in notes]
    return "\n".join(lines)
