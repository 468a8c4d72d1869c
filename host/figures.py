"""The figures of ``armhost reproduce --figures`` (PNG, matplotlib on the Agg backend).

:func:`save_figures` writes :data:`FIGURES` from the comparisons and the pose sweep: the power map with
every motion's path, the end-effector paths in Cartesian space (the paper's Fig. 9), the supply power
during the moves with each energy window marked, and the pose sweep against eq. 7 (Fig. 3) with the
fitted line. matplotlib is imported only here; without it :class:`~host.errors.HostError` says how to
install it.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from host.errors import HostError
from host.experiment import Comparison, Motion
from host.sweep import SweepResult
from protocol.robot import Robot

__all__ = ["FIGURES", "pyplot", "save_figures", "write_figures"]

FIGURES = ("map_paths.png", "cartesian_paths.png", "power_traces.png", "pose_sweep.png", "optimal_timing.png")
MARGIN = 0.1  # the axes span the data and this fraction of it on either side
# Each method its colour, line style and marker, so that paths that run close stay apart.
STYLE: dict[str, dict[str, Any]] = {
    "optimal": {"color": "tab:green", "ls": "-", "marker": None},
    "equal-time": {"color": "tab:red", "ls": "-", "marker": "o"},
    "exact": {"color": "tab:orange", "ls": "--", "marker": "s"},
    "paper": {"color": "tab:purple", "ls": ":", "marker": "^"},
    "linear": {"color": "tab:cyan", "ls": "-.", "marker": None},
}


def pyplot() -> Any:
    """matplotlib's pyplot on the Agg backend; a :class:`HostError` if matplotlib is missing."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as exc:
        raise HostError(
            "--figures needs matplotlib: pip install matplotlib (or install this project with its "
            "'figures' extra: pip install -e '.[figures]')"
        ) from exc
    return plt


def _style(method: str) -> dict[str, Any]:
    return STYLE.get(method, {"color": "k", "ls": "-", "marker": None})


def _motions(comparisons: list[Comparison]) -> list[Motion]:
    """Every method's motion once, in the order first run."""
    seen: dict[str, Motion] = {}
    for c in comparisons:
        for m in c.motions:
            seen.setdefault(m.method, m)
    return list(seen.values())


def save_figures(
    directory: Path, robot: Robot, comparisons: list[Comparison], sweep: SweepResult
) -> list[str]:
    """Write :data:`FIGURES` into ``directory`` (created if needed); returns the paths written.
    Raises :class:`HostError` if matplotlib is missing or a file cannot be written."""
    plt = pyplot()
    makers = (_map, _cartesian, _power, _sweep, _timing)
    return write_figures(
        plt,
        directory,
        [
            (name, partial(make, plt, robot, comparisons, sweep))
            for name, make in zip(FIGURES, makers, strict=True)
        ],
    )


def write_figures(plt: Any, directory: Path, figures: Iterable[tuple[str, Callable[[], Any]]]) -> list[str]:
    """Draw each ``(file name, draw)`` of ``figures`` and save it into ``directory`` (created if
    needed), laid out tightly unless it has a layout of its own; returns the paths written. Raises
    :class:`HostError` if a file cannot be written."""
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise HostError(f"--figures: cannot create {directory}: {exc.strerror or exc}") from exc
    return [_save(plt, draw(), directory / name) for name, draw in figures]


def _map(plt: Any, robot: Robot, comparisons: list[Comparison], sweep: SweepResult) -> Any:
    c0 = comparisons[0]
    grid, costs = c0.grid, c0.costs
    fig, ax = plt.subplots(figsize=(7, 4.4), dpi=110)
    t1, t2 = grid.theta1_deg(), grid.theta2_deg()
    extent = (float(t2[0]), float(t2[-1]), float(t1[0]), float(t1[-1]))
    image = ax.imshow(costs / costs.max(), origin="lower", extent=extent, aspect="auto", cmap="viridis")
    motions = _motions(comparisons)
    for m in motions:
        style = _style(m.method)
        q = np.degrees(m.trajectory.q)
        label = m.method + (f" ({m.moves} moves)" if m.moves is not None else "")
        ax.plot(q[:, 1], q[:, 0], color=style["color"], ls=style["ls"], lw=2, label=label)
        if m.plan is not None and style["marker"]:  # the grid path's nodes, thinned
            deg = m.plan.path_deg[:: max(1, len(m.plan.path_deg) // 12)]
            ax.plot(deg[:, 1], deg[:, 0], ls="none", marker=style["marker"], ms=4, color=style["color"])
    (s1, s2), (g1, g2) = c0.start_deg, c0.goal_deg
    ax.plot([s2], [s1], marker="o", ms=9, mfc="white", mec="k", ls="none", label="start")
    ax.plot([g2], [g1], marker="*", ms=13, mfc="white", mec="k", ls="none", label="goal")
    theta = np.vstack([np.degrees(m.trajectory.q) for m in motions])
    pad = MARGIN * float(np.max(np.ptp(theta, axis=0))) or grid.step_deg
    ax.set_xlim(max(extent[0], theta[:, 1].min() - pad), min(extent[1], theta[:, 1].max() + pad))
    ax.set_ylim(max(extent[2], theta[:, 0].min() - pad), min(extent[3], theta[:, 0].max() + pad))
    ax.set_xlabel("θ2 (°)")
    ax.set_ylabel("θ1 (°)")
    ax.set_title("Gravity power map W (per unit) and the motions (markers: grid nodes)")
    fig.colorbar(image, ax=ax, label="W / W_max")
    ax.legend(loc="best", fontsize=8)
    return fig


def _cartesian(plt: Any, robot: Robot, comparisons: list[Comparison], sweep: SweepResult) -> Any:
    fig, ax = plt.subplots(figsize=(5.4, 4.4), dpi=110)
    for m in _motions(comparisons):
        q = m.trajectory.q
        x = robot.l1 * np.cos(q[:, 0]) + robot.l2 * np.cos(q[:, 0] + q[:, 1])
        y = robot.l1 * np.sin(q[:, 0]) + robot.l2 * np.sin(q[:, 0] + q[:, 1])
        style = _style(m.method)
        ax.plot(x * 1000, y * 1000, color=style["color"], ls=style["ls"], lw=2, label=m.method)
    c0 = comparisons[0]
    for (a, b), marker, name in ((c0.start_deg, "o", "start"), (c0.goal_deg, "*", "goal")):
        t1, t2 = np.radians(a), np.radians(b)
        elbow = (robot.l1 * np.cos(t1), robot.l1 * np.sin(t1))
        tip = (elbow[0] + robot.l2 * np.cos(t1 + t2), elbow[1] + robot.l2 * np.sin(t1 + t2))
        xs, ys = np.array([0, elbow[0], tip[0]]) * 1000, np.array([0, elbow[1], tip[1]]) * 1000
        ax.plot(xs, ys, color="0.55", lw=1, marker=".", zorder=1)
        ax.plot(
            [xs[-1]], [ys[-1]], marker=marker, ms=11, mfc="white", mec="k", ls="none", label=f"{name} pose"
        )
    ax.plot([0], [0], marker="s", ms=9, color="k", ls="none", label="base (shoulder)")
    ax.set_aspect("equal")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("height (mm)")
    ax.set_title("End-effector paths in Cartesian space (Fig. 9)")
    ax.legend(fontsize=7, loc="best")
    return fig


def _power(plt: Any, robot: Robot, comparisons: list[Comparison], sweep: SweepResult) -> Any:
    fig, axes = plt.subplots(len(comparisons), 1, figsize=(7, 2.6 * len(comparisons)), dpi=110, squeeze=False)
    for ax, c in zip(axes[:, 0], comparisons, strict=True):
        for s in c.samples:
            when = (s.reading_tick - s.start_tick) / s.rate_hz
            style = _style(s.method)
            ax.step(when, s.reading_power, where="post", color=style["color"], ls=style["ls"], label=s.method)
        window = c.window_s
        ax.axvspan(0, window, color="0.9", zorder=0, label=f"energy window ({window:.2f} s)")
        ax.axvline(c.deadline_s, color="0.4", lw=1, ls=":", label=f"deadline ({c.deadline_s:.2f} s)")
        ax.set_xlim(-MARGIN * window, (1 + MARGIN) * window)
        ax.set_ylabel("supply power (W)")
        ax.set_title(f"{' vs '.join(c.methods)}: analyzer, 50 ms updates", fontsize=9)
        ax.legend(fontsize=7, loc="upper right")
    axes[-1, 0].set_xlabel("time from the start of the motions (s)")
    return fig


def _sweep(plt: Any, robot: Robot, comparisons: list[Comparison], sweep: SweepResult) -> Any:
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.6), dpi=110)
    ext = (
        float(sweep.theta2_deg[0]),
        float(sweep.theta2_deg[-1]),
        float(sweep.theta1_deg[0]),
        float(sweep.theta1_deg[-1]),
    )
    model = axes[0].imshow(sweep.model, origin="lower", extent=ext, aspect="auto")
    axes[0].set_title("eq. 7: W = τ1² + τ2² (Fig. 3a)")
    fig.colorbar(model, ax=axes[0], label="W (N²·m²)")
    measured = axes[1].imshow(sweep.measured_w, origin="lower", extent=ext, aspect="auto")
    axes[1].set_title("measured supply power (Fig. 3b)")
    fig.colorbar(measured, ax=axes[1], label="supply power (W)")
    for a in axes[:2]:
        a.set_xlabel("θ2 (°)")
        a.set_ylabel("θ1 (°)")
    w, p = sweep.model.ravel(), sweep.measured_w.ravel()
    axes[2].plot(w, p, ls="none", marker=".", color="tab:blue", label="poses")
    line = np.array([w.min(), w.max()])
    axes[2].plot(
        line,
        sweep.slope_w_per_n2m2 * line + sweep.offset_w,
        color="tab:red",
        label=f"fit: {sweep.slope_w_per_n2m2:.1f} W per N²m² × W + {sweep.offset_w:.3f} W",
    )
    axes[2].set_xlabel("W (N²·m²)")
    axes[2].set_ylabel("measured supply power (W)")
    axes[2].set_title(f"measured against eq. 7: r = {sweep.correlation:.5f}")
    axes[2].legend(fontsize=7)
    return fig


def _timing(plt: Any, robot: Robot, comparisons: list[Comparison], sweep: SweepResult) -> Any:
    """The optimal timing: joint velocities of the compared motions on one time axis with the
    velocity limit, and the supply power the analyzer measured beside the model's prediction."""
    from host.energy import electrical

    c = comparisons[-1]  # the one with the most time: where timing choices show
    fig, axes = plt.subplots(3, 1, figsize=(7.5, 7.2), dpi=110, sharex=True)
    vmax = robot.limits.velocity_rad_s
    window = c.window_s
    for m, s in zip(c.motions, c.samples, strict=True):
        style = _style(m.method)
        traj = m.trajectory
        label = f"{m.method} ({traj.duration_s:.2f} s)"
        for j, ax in enumerate(axes[:2]):
            ax.plot(traj.t, traj.qd[:, j], color=style["color"], ls=style["ls"], lw=1.8, label=label)
        when = (s.reading_tick - s.start_tick) / s.rate_hz
        axes[2].step(when, s.reading_power, where="post", color=style["color"], ls=style["ls"], lw=1.6,
                     label=f"{m.method} measured")  # fmt: skip
        e = electrical(robot, traj.q, traj.qd, traj.qdd)
        axes[2].plot(traj.t, e.supply_w, color=style["color"], lw=0.8, alpha=0.7)
    for j, ax in enumerate(axes[:2]):
        ax.axhline(vmax, color="0.4", lw=0.8, ls=":")
        ax.axhline(-vmax, color="0.4", lw=0.8, ls=":", label=f"velocity limit ±{vmax:g} rad/s")
        ax.set_ylabel(f"θ{j + 1} velocity (rad/s)")
    axes[0].set_title(
        f"Timing of the motions (deadline {c.deadline_s:.2f} s, acceleration ≤ "
        f"{c.settings.get('acceleration_limit_rad_s2', 0):g} rad/s²)",
        fontsize=9,
    )
    axes[0].legend(fontsize=7, loc="best")
    axes[2].axvspan(0, window, color="0.92", zorder=0, label=f"energy window ({window:.2f} s)")
    axes[2].set_ylabel("supply power (W)")
    axes[2].set_xlabel("time from the start (s); thin lines: the energy model's prediction")
    axes[2].legend(fontsize=7, loc="upper right")
    axes[2].set_xlim(-MARGIN * window, (1 + MARGIN) * window)
    return fig


def _save(plt: Any, fig: Any, path: Path) -> str:
    if fig.get_layout_engine() is None:
        fig.tight_layout()
    try:
        fig.savefig(path)
    except OSError as exc:
        raise HostError(f"--figures: cannot write {path}: {exc.strerror or exc}") from exc
    finally:
        plt.close(fig)
    return str(path)
